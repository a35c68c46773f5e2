"""Road maps: one geometry model (:class:`RoadMap`), queries at an ego pose, and loading through the
registered map-source plugins."""

from geovla_core.maps.errors import MapError, MapWarning
from geovla_core.maps.geometry import Pose
from geovla_core.maps.loading import find_map_source, load_map, load_tracks
from geovla_core.maps.model import Area, Crosswalk, Intersection, Lane, LaneBoundary, LineType, RoadBoundary
from geovla_core.maps.roadmap import RoadMap
from geovla_core.maps.tracks import LoggedTrack

__all__ = [
    "Area",
    "Crosswalk",
    "Intersection",
    "Lane",
    "LaneBoundary",
    "LineType",
    "LoggedTrack",
    "MapError",
    "MapWarning",
    "Pose",
    "RoadBoundary",
    "RoadMap",
    "find_map_source",
    "load_map",
    "load_tracks",
]
