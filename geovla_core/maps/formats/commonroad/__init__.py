"""CommonRoad XML (2020a and 2018b) map source on lxml, built into geovla-core (docs/map-formats/commonroad.md)."""

from .lanelets import read_roadmap
from .obstacles import read_tracks
from .plugin import CommonRoadSource, geovla_api

__all__ = ["CommonRoadSource", "geovla_api", "read_roadmap", "read_tracks"]
