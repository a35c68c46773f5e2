"""NAVSIM v1.1 metric caches read without nuplan-devkit or navsim, into geovla types.

A metric cache is a folder ``<cache>/<log_name>/<scenario_type>/<token>/metric_cache.pkl`` (each file an
xz-compressed pickle of NAVSIM's ``MetricCache``) plus ``<cache>/metadata/*.csv`` listing the files, one CSV per
caching node (NAVSIM's ``MetricCacheLoader`` reads only the first CSV in ``metadata/``, :func:`cache_files` all of
them; the token is a row's second-last path component). Files are read through :func:`geovla_core.io.safe_load` with exactly the globals NAVSIM writes
(:mod:`.allowlist`), then converted:

* :func:`read_metric_cache` -> :class:`MetricCacheScene`: every field of the ``MetricCache`` as arrays and
  shapely geometries (ego state, PDM-Closed trajectory, the 51-frame observation, drivable map, route,
  centerline);
* :meth:`MetricCacheScene.to_scoring_scene` -> :class:`geovla_core.scoring.ScoringScene`, which the core's
  PDM scorer scores as NAVSIM's ``pdm_score()`` scores the cache;
* :func:`load_metric_cache` -> every scene of a cache folder (what ``geovla evaluate --metric-cache`` uses).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
import shapely

from geovla_core.errors import DatasetError
from geovla_core.io import StandIn, safe_load
from geovla_core.scoring import EgoInit, MapPolygon, ScoringScene, Track
from geovla_core.scoring.constants import DT, NUM_STATES
from geovla_core.scoring.constants import OBJECT_TYPES as SCORABLE_TYPES

from .allowlist import METRIC_CACHE_GLOBALS

# nuplan SemanticMapLayer values that PDMDrivableMap holds (ROADBLOCK_CONNECTOR 18 is never stored)
SEMANTIC_LAYERS = {0: "LANE", 1: "INTERSECTION", 11: "LANE_CONNECTOR", 15: "CARPARK_AREA", 17: "ROADBLOCK",
                   18: "ROADBLOCK_CONNECTOR"}
# nuplan TrackedObjectType values
OBJECT_TYPES = {0: "vehicle", 1: "pedestrian", 2: "bicycle", 3: "traffic_cone", 4: "barrier", 5: "czone_sign",
                6: "generic_object", 7: "ego"}
CACHE_FILE = "metric_cache.pkl"


class MetricCacheError(DatasetError):
    """A metric cache folder or file is malformed; the message names the file and the field."""


@dataclass(frozen=True)
class ObservedObject:
    """An object of the observation as NAVSIM keeps it at its FIRST appearance (``_unique_objects``)."""

    token: str
    type: str
    center: tuple[float, float, float]  # box centre x, y, heading
    length: float
    width: float
    height: float
    velocity: tuple[float, float]  # world frame; (0, 0) for static objects


@dataclass(frozen=True)
class MetricCacheScene:
    """One NAVSIM metric cache, in geovla terms (world frame, metres, seconds, radians)."""

    token: str
    log_name: str
    scenario_type: str
    path: Path
    file_path: str  # the path NAVSIM recorded inside the cache
    ego: EgoInit  # rear axle pose, body-frame velocity / acceleration
    ego_center: tuple[float, float, float]  # the stored box centre (nuPlan keeps the centre)
    trajectory: np.ndarray  # (n, 3) PDM-Closed rear-axle x, y, heading
    trajectory_time_us: np.ndarray  # (n,) int64
    trajectory_velocity: np.ndarray  # (n, 4) body-frame vx, vy, ax, ay of each state
    observation_tokens: tuple[tuple[str, ...], ...]  # per frame (51 at 0.1 s)
    observation_polygons: tuple[np.ndarray, ...]  # per frame, shapely polygons aligned with the tokens
    objects: dict[str, ObservedObject]
    drivable_tokens: tuple[str, ...]
    drivable_layers: tuple[str, ...]
    drivable_polygons: np.ndarray  # shapely polygons, NAVSIM's order (roadblocks, lanes, connectors, ...)
    route_lane_ids: tuple[str, ...]
    centerline: np.ndarray  # (n, 3) x, y, heading
    observation_sample_interval_s: float = 0.1
    extra: dict[str, Any] = field(default_factory=dict)
    trajectory_steering: np.ndarray | None = None  # (n,) tire steering angle of each state (None: zeros)

    def __post_init__(self) -> None:
        if self.trajectory_steering is None:
            object.__setattr__(self, "trajectory_steering", np.zeros(len(self.trajectory)))

    def to_scoring_scene(self):
        """The core's :class:`~geovla_core.scoring.ScoringScene` of this cache (``agent_trajectory`` unset)."""
        polygons = []
        for tok, layer, geom in zip(self.drivable_tokens, self.drivable_layers, self.drivable_polygons):
            exterior = shapely.get_coordinates(geom.exterior)
            interiors = tuple(shapely.get_coordinates(r) for r in geom.interiors)
            polygons.append(MapPolygon(tok, layer, exterior, interiors))
        tracks = [self._track(obj) for obj in self.objects.values()]
        reference, reference_time_us = self._reference_states()
        return ScoringScene(
            token=self.token, polygons=tuple(polygons), route_lane_ids=self.route_lane_ids,
            centerline=self.centerline, ego=self.ego, tracks=tuple(t for t in tracks if t is not None),
            reference_trajectory=reference, reference_time_us=reference_time_us,
            meta={"source": "navsim-metric-cache", "log_name": self.log_name, "scenario_type": self.scenario_type,
                  "file": str(self.path)},
        )

    def _track(self, obj: ObservedObject) -> Track | None:
        """The object's 51 box-centre states, each frame's centre and heading taken from its polygon."""
        if obj.type not in SCORABLE_TYPES:
            return None
        states = np.full((len(self.observation_tokens), 5), np.nan)
        sizes = np.full((len(self.observation_tokens), 2), np.nan)
        for i, (tokens, polys) in enumerate(zip(self.observation_tokens, self.observation_polygons)):
            try:
                j = tokens.index(obj.token)
            except ValueError:
                continue
            ring = shapely.get_coordinates(polys[j])  # FL, RL, RR, FR, FL (nuPlan OrientedBox corners)
            cx, cy = 0.5 * (ring[0] + ring[2])
            heading = math.atan2(ring[0, 1] - ring[1, 1], ring[0, 0] - ring[1, 0])
            states[i] = (cx, cy, heading, *obj.velocity)
            sizes[i] = (math.dist(ring[0], ring[1]), math.dist(ring[0], ring[3]))
        seen = np.flatnonzero(np.isfinite(states).all(axis=1))
        if len(seen) == 0:
            return None
        # the first appearance is the stored object itself: take its exact pose (type, speed and heading
        # of the first appearance are what NAVSIM's collision classifier reads)
        states[seen[0], :3] = obj.center
        # NAVSIM interpolates logged boxes, so their size may change over the frames; keep it per frame then
        varying = np.abs(sizes[seen] - (obj.length, obj.width)).max() > 1e-9
        sizes[seen[0]] = (obj.length, obj.width)
        return Track(obj.token, obj.type, obj.length, obj.width, obj.height, states, sizes if varying else None)

    def _reference_states(self) -> tuple[np.ndarray, np.ndarray | None]:
        """PDM-Closed's trajectory for the scorer, as NAVSIM's ``pdm_score`` hands it to the simulator: every stored
        state, ``(n, 8)`` rear-axle x, y, heading, vx, vy, ax, ay, steering angle, and their times.

        NAVSIM samples the whole ``InterpolatedTrajectory`` (``get_trajectory_as_array``: query times
        ``int((k * 0.1 + t0_s) * 1e6)``, clipped to the trajectory's own first and last time, linear in
        x, y, velocity, acceleration and steering angle, heading unwrapped and wrapped back); the core does that
        sampling (:func:`geovla_core.scoring.trajectory.reference_proposal_states`). PDM-Closed writes its 51
        states on the 0.1 s grid from t0, the core's default: the times are then None. A trajectory stored at
        other times keeps them (``ScoringScene.reference_time_us``), so the core samples the stored states
        themselves at NAVSIM's query times, not a grid put between them."""
        t = np.asarray(self.trajectory_time_us, dtype=np.int64)
        states = np.column_stack([self.trajectory, self.trajectory_velocity, self.trajectory_steering])
        grid = self.ego.time_us + np.arange(len(t), dtype=np.int64) * int(round(DT * 1e6))
        if len(t) >= NUM_STATES and np.array_equal(t, grid):
            return states.copy(), None
        return states.copy(), t.copy()


# ----------------------------------------------------------------------------------------------- parsing
class _Reader:
    """Converts the stand-in tree of one file; every error names the file and the field."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, what: str) -> MetricCacheError:
        return MetricCacheError(f"{self.path}: {what}")

    def obj(self, value: Any, cls_name: str, where: str) -> StandIn:
        if not isinstance(value, StandIn) or not value.foreign.endswith("." + cls_name):
            got = value.foreign if isinstance(value, StandIn) else type(value).__name__
            raise self.fail(f"{where}: expected a {cls_name}, got {got}")
        return value

    def field(self, value: StandIn, key: str, where: str) -> Any:
        if not isinstance(value.state, dict) or key not in value.state:
            raise self.fail(f"{where}: {value.foreign.rsplit('.', 1)[-1]} has no field {key!r}")
        return value.state[key]

    def num(self, value: Any, where: str) -> float:
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise self.fail(f"{where}: expected a number, got {type(value).__name__}") from None
        if not math.isfinite(v):
            raise self.fail(f"{where}: expected a finite number, got {v}")
        return v

    def se2(self, value: Any, where: str) -> tuple[float, float, float]:
        s = self.obj(value, "StateSE2", where)
        return tuple(self.num(self.field(s, k, where), f"{where}.{k}") for k in ("x", "y", "heading"))

    def vec2(self, value: Any, where: str) -> tuple[float, float]:
        s = self.obj(value, "StateVector2D", where)
        return self.num(self.field(s, "_x", where), f"{where}.x"), self.num(self.field(s, "_y", where), f"{where}.y")

    def enum(self, value: Any, cls_name: str, names: dict[int, str], where: str) -> str:
        e = self.obj(value, cls_name, where)
        if len(e.args) != 1 or int(e.args[0]) not in names:
            raise self.fail(f"{where}: unknown {cls_name} {e.args!r}")
        return names[int(e.args[0])]

    def polygon(self, value: Any, where: str) -> shapely.Polygon:
        if not isinstance(value, shapely.Polygon):
            raise self.fail(f"{where}: expected a shapely Polygon, got {type(value).__name__}")
        return value

    # ---- nuPlan objects
    def ego_values(self, value: Any, where: str) -> tuple:
        """``(rear-axle x, y, heading, vx, vy, ax, ay, time_us, steering angle, steering rate, angular velocity,
        angular acceleration)`` and the stored box centre of a nuPlan ``EgoState``."""
        ego = self.obj(value, "EgoState", where)
        fp = self.obj(self.field(ego, "_car_footprint", where), "CarFootprint", f"{where}.car_footprint")
        center = self.se2(self.field(fp, "_center", f"{where}.car_footprint"), f"{where}.car_footprint.center")
        params = self.obj(self.field(fp, "_vehicle_parameters", where), "VehicleParameters", f"{where}.vehicle_parameters")
        if len(params.args) < 5:
            raise self.fail(f"{where}.vehicle_parameters: expected 8 constructor arguments, got {len(params.args)}")
        front, rear = self.num(params.args[1], f"{where}.front_length"), self.num(params.args[2], f"{where}.rear_length")
        rear_axle_to_center = (front + rear) / 2.0 - rear  # nuplan VehicleParameters.rear_axle_to_center
        # nuplan CarFootprint.rear_axle: translate_longitudinally(center, -rear_axle_to_center)
        d = -rear_axle_to_center
        x = float(center[0] + d * np.cos(center[2]))
        y = float(center[1] + d * np.sin(center[2]))
        dyn = self.obj(self.field(ego, "_dynamic_car_state", where), "DynamicCarState", f"{where}.dynamic_car_state")
        dw = f"{where}.dynamic_car_state"
        vx, vy = self.vec2(self.field(dyn, "_rear_axle_velocity_2d", dw), f"{dw}.rear_axle_velocity_2d")
        ax, ay = self.vec2(self.field(dyn, "_rear_axle_acceleration_2d", dw), f"{dw}.rear_axle_acceleration_2d")
        tp = self.obj(self.field(ego, "_time_point", where), "TimePoint", f"{where}.time_point")
        time_us = self.field(tp, "time_us", f"{where}.time_point")
        if isinstance(time_us, bool) or not isinstance(time_us, (int, np.integer)) or time_us < 0:
            raise self.fail(f"{where}.time_point.time_us: expected a non-negative integer, got {time_us!r}")
        opt = lambda v, w: 0.0 if v is None else self.num(v, w)  # noqa: E731
        values = (x, y, center[2], vx, vy, ax, ay, int(time_us),
                  opt(self.field(ego, "_tire_steering_angle", where), f"{where}.tire_steering_angle"),
                  opt(dyn.get("_tire_steering_rate"), f"{dw}.tire_steering_rate"),
                  opt(dyn.get("_angular_velocity"), f"{dw}.angular_velocity"),
                  opt(dyn.get("_angular_acceleration"), f"{dw}.angular_acceleration"))
        return values, center

    def ego_state(self, value: Any, where: str) -> tuple[EgoInit, tuple[float, float, float]]:
        v, center = self.ego_values(value, where)
        return EgoInit(x=v[0], y=v[1], heading=v[2], vx=v[3], vy=v[4], ax=v[5], ay=v[6], time_us=v[7],
                       tire_steering_angle=v[8], tire_steering_rate=v[9], angular_velocity=v[10],
                       angular_acceleration=v[11]), center

    def box(self, value: Any, where: str) -> tuple[tuple[float, float, float], float, float, float]:
        b = self.obj(value, "OrientedBox", where)
        return (self.se2(self.field(b, "_center", where), f"{where}.center"),
                self.num(self.field(b, "_length", where), f"{where}.length"),
                self.num(self.field(b, "_width", where), f"{where}.width"),
                self.num(self.field(b, "_height", where), f"{where}.height"))

    def tracked_object(self, token: str, value: Any, where: str) -> ObservedObject:
        if not isinstance(value, StandIn) or value.foreign.rsplit(".", 1)[-1] not in ("Agent", "StaticObject"):
            got = value.foreign if isinstance(value, StandIn) else type(value).__name__
            raise self.fail(f"{where}: expected an Agent or StaticObject, got {got}")
        typ = self.enum(self.field(value, "_tracked_object_type", where), "TrackedObjectType", OBJECT_TYPES,
                        f"{where}.tracked_object_type")
        center, length, width, height = self.box(self.field(value, "_box", where), f"{where}.box")
        vel = value.get("_velocity") if value.foreign.endswith(".Agent") else None
        velocity = (0.0, 0.0) if vel is None else self.vec2(vel, f"{where}.velocity")
        return ObservedObject(token, typ, center, length, width, height, velocity)

    # ---- the MetricCache
    def metric_cache(self, root: Any, token: str, log_name: str, scenario_type: str) -> MetricCacheScene:
        mc = self.obj(root, "MetricCache", "MetricCache")
        ego, center = self.ego_state(self.field(mc, "ego_state", "MetricCache"), "ego_state")
        trajectory, times, vel, steer = self.trajectory(self.field(mc, "trajectory", "MetricCache"))
        tokens, polys, objects, dt = self.observation(self.field(mc, "observation", "MetricCache"))
        d_tokens, d_layers, d_polys = self.drivable(self.field(mc, "drivable_area_map", "MetricCache"))
        route = self.field(mc, "route_lane_ids", "MetricCache")
        if not isinstance(route, (list, tuple)) or not all(isinstance(r, str) for r in route):
            raise self.fail("route_lane_ids: expected a list of strings")
        path = self.obj(self.field(mc, "centerline", "MetricCache"), "PDMPath", "centerline")
        if len(path.args) != 1 or not isinstance(path.args[0], list) or len(path.args[0]) < 2:
            raise self.fail("centerline: expected a PDMPath of at least 2 StateSE2")
        centerline = np.array([self.se2(s, f"centerline[{i}]") for i, s in enumerate(path.args[0])])
        file_path = mc.get("file_path")
        return MetricCacheScene(
            token=token, log_name=log_name, scenario_type=scenario_type, path=self.path,
            file_path=str(file_path) if isinstance(file_path, PurePosixPath) else "", ego=ego, ego_center=center,
            trajectory=trajectory, trajectory_time_us=times, trajectory_velocity=vel, trajectory_steering=steer,
            observation_tokens=tokens,
            observation_polygons=polys, objects=objects, drivable_tokens=d_tokens, drivable_layers=d_layers,
            drivable_polygons=d_polys, route_lane_ids=tuple(route), centerline=centerline,
            observation_sample_interval_s=dt,
        )

    def trajectory(self, value: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        t = self.obj(value, "InterpolatedTrajectory", "trajectory")
        if len(t.args) != 1 or not isinstance(t.args[0], list) or len(t.args[0]) < 2:
            raise self.fail("trajectory: expected an InterpolatedTrajectory of at least 2 EgoStates")
        poses, times, vel, steer = [], [], [], []
        for i, s in enumerate(t.args[0]):
            v, _ = self.ego_values(s, f"trajectory[{i}]")
            poses.append(v[:3])
            times.append(v[7])
            vel.append(v[3:7])
            steer.append(v[8])
        times_arr = np.array(times, dtype=np.int64)
        if np.any(np.diff(times_arr) <= 0):
            raise self.fail("trajectory: time points are not increasing")
        return np.array(poses), times_arr, np.array(vel), np.array(steer)

    def observation(self, value: Any):
        obs = self.obj(value, "PDMObservation", "observation")
        maps = self.field(obs, "_occupancy_maps", "observation")
        if not isinstance(maps, list) or not maps:
            raise self.fail("observation._occupancy_maps: expected a non-empty list")
        # NAVSIM's scorer skips red-light polygons (token contains _red_light_token) and the tracks in
        # _collided_track_ids in both NC and TTC: leaving them out of the observation is the same
        red = str(obs.get("_red_light_token") or "red_light")
        collided = {str(t) for t in (obs.get("_collided_track_ids") or [])}
        tokens, polys = [], []
        for i, m in enumerate(maps):
            om = self.obj(m, "PDMOccupancyMap", f"observation._occupancy_maps[{i}]")
            if len(om.args) < 2 or len(om.args[0]) != len(om.args[1]):
                raise self.fail(f"observation._occupancy_maps[{i}]: expected (tokens, geometries) of equal length")
            keep = [j for j, t in enumerate(om.args[0]) if red not in str(t) and str(t) not in collided]
            tokens.append(tuple(str(om.args[0][j]) for j in keep))
            polys.append(np.array([self.polygon(om.args[1][j], f"observation._occupancy_maps[{i}][{j}]")
                                   for j in keep], dtype=object))
        unique = self.field(obs, "_unique_objects", "observation")
        if not isinstance(unique, dict):
            raise self.fail("observation._unique_objects: expected a dict")
        objects = {str(k): self.tracked_object(str(k), v, f"observation._unique_objects[{k!r}]")
                   for k, v in unique.items()}
        missing = sorted({t for ts in tokens for t in ts} - set(objects))
        if missing:
            raise self.fail(f"observation: tokens {missing[:3]} are in the occupancy maps but not in _unique_objects")
        dt = self.num(obs.get("_sample_interval", 0.1), "observation._sample_interval")
        return tuple(tokens), tuple(polys), objects, dt

    def drivable(self, value: Any):
        dm = self.obj(value, "PDMDrivableMap", "drivable_area_map")
        if len(dm.args) < 3 or not (len(dm.args[0]) == len(dm.args[1]) == len(dm.args[2])):
            raise self.fail("drivable_area_map: expected (tokens, map types, geometries) of equal length")
        tokens = tuple(str(t) for t in dm.args[0])
        layers = tuple(self.enum(v, "SemanticMapLayer", SEMANTIC_LAYERS, f"drivable_area_map.map_types[{i}]")
                       for i, v in enumerate(dm.args[1]))
        polys = np.array([self.polygon(g, f"drivable_area_map.geometries[{i}]") for i, g in enumerate(dm.args[2])],
                         dtype=object)
        return tokens, layers, polys


def read_metric_cache(path: str | Path, token: str | None = None, log_name: str = "",
                      scenario_type: str = "") -> MetricCacheScene:
    """One ``metric_cache.pkl`` (token, log and scenario type default to its folder names)."""
    path = Path(path)
    parts = path.parts
    token = token or (parts[-2] if len(parts) >= 2 else path.stem)
    log_name = log_name or (parts[-4] if len(parts) >= 4 else "")
    scenario_type = scenario_type or (parts[-3] if len(parts) >= 3 else "")
    root = safe_load(path, METRIC_CACHE_GLOBALS, format_name="NAVSIM v1.1 metric-cache")  # errors name the file
    return _Reader(path).metric_cache(root, token, log_name, scenario_type)


def cache_files(cache_dir: str | Path) -> list[tuple[str, Path]]:
    """``(token, file)`` of every cache file, as NAVSIM's ``MetricCacheLoader`` finds them: the rows of the CSVs in
    ``metadata/`` (header skipped), resolved against the cache folder's parent when relative (NAVSIM records the path
    it was given); without metadata, the ``*/*/*/metric_cache.pkl`` files. A cache written by several nodes has one
    CSV per node (``..._metadata_node_<rank>.csv``): all are read, in name order (NAVSIM's loader reads only the first
    its directory listing returns, silently dropping the other nodes' scenes). A token listed twice is an error naming
    both places, unless two CSVs list the same file for it."""
    cache_dir = Path(cache_dir)
    if not cache_dir.is_dir():
        raise MetricCacheError(f"{cache_dir}: no such metric-cache folder")
    csvs = sorted((cache_dir / "metadata").glob("*.csv"))
    if not csvs:
        found = sorted(cache_dir.glob(f"*/*/*/{CACHE_FILE}"))
        if not found:
            raise MetricCacheError(f"{cache_dir}: no metadata/*.csv and no <log>/<scenario_type>/<token>/{CACHE_FILE}")
        return [(f.parent.name, f) for f in found]
    out: list[tuple[str, Path]] = []
    seen: dict[str, tuple[Path, int, Path]] = {}
    for csv_file in csvs:
        with open(csv_file, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
        for n, row in enumerate(rows[1:], 2):
            if not row or not row[0].strip():
                continue
            where = f"{csv_file}:{n}"
            rel = Path(row[0].strip())
            if len(rel.parts) < 2:
                raise MetricCacheError(f"{where}: {row[0]!r} is not a <...>/<token>/{CACHE_FILE} path")
            token = rel.parts[-2]
            path = _resolve(rel, cache_dir, where)
            if token in seen:
                first_file, first_line, first_path = seen[token]
                if first_file != csv_file and first_path == path:
                    continue  # nodes that each cached the same scene list the same file
                first = f"line {first_line}" if first_file == csv_file else f"{first_file}:{first_line}"
                raise MetricCacheError(f"{where}: token {token!r} listed twice (first at {first})")
            seen[token] = (csv_file, n, path)
            out.append((token, path))
    if not out:
        raise MetricCacheError(f"{cache_dir / 'metadata'}: its CSVs list no cache files")
    return out


def _resolve(rel: Path, cache_dir: Path, where: str) -> Path:
    if rel.is_absolute():
        if rel.is_file():
            return rel
        candidates = []
    else:
        candidates = [cache_dir.parent / rel, cache_dir / rel, Path.cwd() / rel]
    # the cache may have been moved: its last four components are <log>/<scenario_type>/<token>/file
    candidates.append(cache_dir.joinpath(*rel.parts[-4:]))
    for c in candidates:
        if c.is_file():
            return c
    raise MetricCacheError(f"{where}: cache file {rel} not found under {cache_dir}")


def _read_one(item: tuple[str, Path]) -> MetricCacheScene:
    token, f = item
    rel = f.parts
    return read_metric_cache(f, token=token, log_name=rel[-4] if len(rel) >= 4 else "",
                             scenario_type=rel[-3] if len(rel) >= 3 else "")


def _scene_one(item: tuple[str, Path]):
    return _read_one(item).to_scoring_scene()


def iter_metric_cache(cache_dir: str | Path) -> Iterator[MetricCacheScene]:
    for item in cache_files(cache_dir):
        yield _read_one(item)


def load_metric_cache(cache_dir: str | Path, workers: int = 1) -> list:
    """Every scene of a metric-cache folder as core :class:`~geovla_core.scoring.ScoringScene` objects, in the
    metadata's order; ``workers > 1`` reads the files in that many processes."""
    items = cache_files(cache_dir)
    if workers <= 1 or len(items) < 2 * workers:
        return [_scene_one(i) for i in items]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else None)
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        return list(pool.map(_scene_one, items, chunksize=max(1, len(items) // (8 * workers))))
