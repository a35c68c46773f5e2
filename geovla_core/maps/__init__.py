"""Road maps: one geometry model (:class:`RoadMap`), queries at an ego pose, and loading through the
registered map-source plugins.

Model: :class:`RoadMap`, :class:`Lane`, :class:`LaneBoundary`, :class:`LineType`, :class:`Intersection`,
:class:`Crosswalk`, :class:`RoadBoundary`, :class:`Area`, :class:`LoggedTrack`.
Queries: :func:`ego_lane`, :func:`lane_position`, :func:`boundary_distances`, :func:`road_shape_ahead`,
:func:`next_intersection`, :func:`merges_and_splits_ahead`, :func:`allowed_manoeuvres`, :func:`ego_context`.
Loading: :func:`load_map`, :func:`load_tracks`, :func:`find_map_source`; :func:`head_contains` for sources.
Routing: :func:`path_ahead`, :func:`route_from`, :func:`shortest_route`, :class:`Route`.
Hand-built maps with known answers: :mod:`geovla_core.maps.synthetic`; bundled samples: :func:`sample_map`.
"""

from geovla_core.maps.context import EgoContext, ego_context
from geovla_core.maps.errors import MapError, MapWarning
from geovla_core.maps.geometry import Pose, from_ego, to_ego
from geovla_core.maps.junctions import (
    JunctionInfo,
    LaneEvent,
    Manoeuvres,
    allowed_manoeuvres,
    count_arms,
    junction_kind,
    junction_of,
    merges_and_splits_ahead,
    next_intersection,
    turn_of,
)
from geovla_core.maps.loading import (
    find_map_source,
    head_contains,
    load_map,
    load_tracks,
)
from geovla_core.maps.model import (
    Area,
    Crosswalk,
    Intersection,
    Lane,
    LaneBoundary,
    LineType,
    RoadBoundary,
)
from geovla_core.maps.queries import (
    BoundaryDistances,
    LaneMatch,
    LanePosition,
    boundary_distances,
    boundary_line_types,
    ego_lane,
    lane_position,
    lateral_chain,
)
from geovla_core.maps.roadmap import RoadMap
from geovla_core.maps.routing import (
    Route,
    path_ahead,
    route_from,
    shortest_route,
    straightest_successor,
)
from geovla_core.maps.samples import sample_map, sample_maps
from geovla_core.maps.shape import (
    RoadShape,
    curvature_profile,
    polyline_shape,
    road_shape_ahead,
)
from geovla_core.maps.tracks import LoggedTrack

__all__ = [
    "Area", "BoundaryDistances", "Crosswalk", "EgoContext", "Intersection", "JunctionInfo", "Lane",
    "LaneBoundary", "LaneEvent", "LaneMatch", "LanePosition", "LineType", "LoggedTrack", "Manoeuvres",
    "MapError", "MapWarning", "Pose", "RoadBoundary", "RoadMap", "RoadShape", "Route",
    "allowed_manoeuvres", "boundary_distances", "boundary_line_types", "count_arms", "curvature_profile",
    "ego_context", "ego_lane", "find_map_source", "from_ego", "head_contains", "junction_kind", "junction_of",
    "lane_position", "lateral_chain", "load_map", "load_tracks", "merges_and_splits_ahead", "next_intersection",
    "path_ahead", "polyline_shape", "road_shape_ahead", "route_from", "sample_map", "sample_maps", "shortest_route",
    "straightest_successor", "to_ego", "turn_of",
]
