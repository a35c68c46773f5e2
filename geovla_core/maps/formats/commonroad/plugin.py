"""The CommonRoad map source, registered with geovla through the ``geovla_register_map_sources`` hook."""

from __future__ import annotations

from pathlib import Path

from geovla_core import hookimpl
from geovla_core.maps import LoggedTrack, RoadMap, head_contains

from .lanelets import read_roadmap
from .obstacles import read_tracks

geovla_api = ">=1.0,<2"

__all__ = ["CommonRoadSource", "geovla_api", "geovla_register_map_sources"]


class CommonRoadSource:
    """Reads CommonRoad scenario XML (2020a and 2018b) with lxml."""

    name = "commonroad"
    suffixes: tuple[str, ...] = (".xml",)

    def can_load(self, path: str | Path) -> bool:
        """True when the file's first 4 KiB contain a ``<commonRoad`` root tag."""
        return head_contains(path, b"<commonRoad")

    def load(self, path: str | Path) -> RoadMap:
        return read_roadmap(path)

    def load_tracks(self, path: str | Path) -> list[LoggedTrack]:
        return read_tracks(path)


@hookimpl
def geovla_register_map_sources(register) -> None:
    register("commonroad", CommonRoadSource(), description="CommonRoad XML 2020a/2018b: lanelets, intersections, dynamic obstacles")
