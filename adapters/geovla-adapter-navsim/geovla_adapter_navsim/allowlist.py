"""Exactly the globals NAVSIM v1.1 metric caches and submission pickles hold, mapped to geovla stand-ins.

The lists come from a recording unpickler run over real files written by NAVSIM v1.1 with nuplan-devkit
v1.2 (``tests/data/navsim-metric-cache/README.md``, "Globals inside the pickles"). nuPlan / NAVSIM classes
become :class:`geovla_core.io.StandIn` subclasses (their constructor arguments and pickled state are kept
and converted by :mod:`.metric_cache` / :mod:`.submission`); numpy, shapely and pathlib globals map to the
real, side-effect-free functions.
"""

from __future__ import annotations

import pathlib
from typing import Any

import shapely

from geovla_core.io import NUMPY_GLOBALS, stand_ins

_NUPLAN = "nuplan.common.actor_state"
_PDM = "navsim.planning.simulation.planner.pdm_planner"

METRIC_CACHE_CLASSES = (
    "navsim.planning.metric_caching.metric_cache.MetricCache",
    f"{_PDM}.observation.pdm_observation.PDMObservation",
    f"{_PDM}.observation.pdm_occupancy_map.PDMDrivableMap",
    f"{_PDM}.observation.pdm_occupancy_map.PDMOccupancyMap",
    f"{_PDM}.utils.pdm_path.PDMPath",
    f"{_NUPLAN}.agent.Agent",
    f"{_NUPLAN}.car_footprint.CarFootprint",
    f"{_NUPLAN}.dynamic_car_state.DynamicCarState",
    f"{_NUPLAN}.ego_state.EgoState",
    f"{_NUPLAN}.oriented_box.OrientedBox",
    f"{_NUPLAN}.scene_object.SceneObjectMetadata",
    f"{_NUPLAN}.state_representation.StateSE2",
    f"{_NUPLAN}.state_representation.StateVector2D",
    f"{_NUPLAN}.state_representation.TimePoint",
    f"{_NUPLAN}.static_object.StaticObject",
    f"{_NUPLAN}.tracked_objects_types.TrackedObjectType",
    f"{_NUPLAN}.vehicle_parameters.VehicleParameters",
    "nuplan.common.maps.maps_datatypes.SemanticMapLayer",
    "nuplan.planning.simulation.trajectory.interpolated_trajectory.InterpolatedTrajectory",
)

SUBMISSION_CLASSES = (
    "navsim.common.dataclasses.Trajectory",
    "nuplan.planning.simulation.trajectory.trajectory_sampling.TrajectorySampling",
)


def _from_wkb(data: Any) -> shapely.Geometry:
    return shapely.from_wkb(bytes(data))


METRIC_CACHE_GLOBALS: dict[tuple[str, str], Any] = {
    **NUMPY_GLOBALS,
    **stand_ins(*METRIC_CACHE_CLASSES),
    ("shapely.io", "from_wkb"): _from_wkb,
    # MetricCache.file_path; the pure variant never touches the file system
    ("pathlib", "PosixPath"): pathlib.PurePosixPath,
}

SUBMISSION_GLOBALS: dict[tuple[str, str], Any] = {**NUMPY_GLOBALS, **stand_ins(*SUBMISSION_CLASSES)}
