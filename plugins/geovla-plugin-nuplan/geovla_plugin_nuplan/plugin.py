"""The nuPlan map source and the OpenScene/NAVSIM scene source, registered through geovla's hooks."""

from __future__ import annotations

from pathlib import Path

from geovla_core import hookimpl
from geovla_core.maps import RoadMap

geovla_api = ">=1.0,<2"


class NuPlanMapSource:
    """Reads nuPlan GeoPackage maps (``<location>/<version>/map.gpkg``) into a :class:`RoadMap`."""

    name = "nuplan"
    suffixes: tuple[str, ...] = (".gpkg",)

    def can_load(self, path: str | Path) -> bool:
        """True for SQLite files named ``*.gpkg`` (a damaged one is still ours, so its error is clear)."""
        from geovla_core.maps import head_contains

        from .gpkg import SQLITE_MAGIC

        return str(path).lower().endswith(".gpkg") and head_contains(path, SQLITE_MAGIC, len(SQLITE_MAGIC))

    def load(self, path: str | Path) -> RoadMap:
        from .roadmap import load_nuplan_map

        return load_nuplan_map(path)


class NavsimSceneSource:
    """OpenScene / NAVSIM logs (``<data>/navsim_logs/<split>/*.pkl``), sensor blobs
    (``<data>/sensor_blobs/<split>/<log>/CAM_F0/*.jpg``) and nuPlan maps (``maps``, default ``<data>/maps``)
    -> scenes with NAVSIM's scene semantics (:mod:`geovla_plugin_nuplan.navsim_scenes`).

    Options: ``tokens`` / ``logs`` (keep only these), ``frame_interval`` (frames between scene starts;
    default 14, no overlap), ``has_route`` (default True), ``holdout`` (mark the scenes held out),
    ``limit`` (at most this many scenes).
    """

    name = "navsim"

    def scenes(self, data, split, maps=None, **options):
        from .navsim_scenes import iter_navsim_scenes

        return iter_navsim_scenes(data, split, maps, **options)


@hookimpl
def geovla_register_scene_sources(register) -> None:
    register("navsim", NavsimSceneSource(), description="OpenScene/NAVSIM logs + CAM_F0 sensor blobs + nuPlan maps")


@hookimpl
def geovla_register_map_sources(register) -> None:
    register("nuplan", NuPlanMapSource(), description="nuPlan GeoPackage maps (.gpkg; lanes, connectors, roadblocks)")
