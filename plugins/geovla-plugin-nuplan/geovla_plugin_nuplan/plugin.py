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

    Options: ``tokens`` / ``logs`` (keep only these), ``scene_filter`` (a token list file or NAVSIM's
    scene-filter YAML, e.g. navtrain.yaml: its tokens, log names, frame interval, has_route, max scenes),
    ``frame_interval`` (frames between scene starts; default 14, no overlap; 1 with a token list),
    ``has_route`` (default True), ``holdout`` (mark the scenes held out), ``limit`` (at most this many).
    """

    name = "navsim"

    def scenes(self, data, split, maps=None, scene_filter=None, **options):
        from .navsim_scenes import iter_navsim_scenes, read_scene_filter

        if scene_filter is not None:
            options = {**read_scene_filter(scene_filter), **options}
        return iter_navsim_scenes(data, split, maps, **options)


@hookimpl
def geovla_register_scene_sources(register) -> None:
    register("navsim", NavsimSceneSource(), description="OpenScene/NAVSIM logs + CAM_F0 sensor blobs + nuPlan maps")


@hookimpl
def geovla_register_map_sources(register) -> None:
    register("nuplan", NuPlanMapSource(), description="nuPlan GeoPackage maps (.gpkg; lanes, connectors, roadblocks)")


@hookimpl
def geovla_register_scoring_formats(register) -> None:
    from .raw_scoring import NavsimRawReader

    register("navsim-raw", NavsimRawReader(),
             description="raw NAVSIM data (navsim_logs/<split>/*.pkl + nuPlan maps): metric caches rebuilt, PDM-Closed")
