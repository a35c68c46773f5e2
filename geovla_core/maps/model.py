"""The one road-geometry model every map source produces and every later stage reads.

Conventions (all sources must follow them):

* coordinates are metres in a local Cartesian map frame (sources project lat/lon themselves);
* a lane's centerline and both of its boundaries run in the lane's driving direction, so the
  left boundary is on the driver's left;
* ids are strings, unique per element kind within one map;
* ``predecessors``/``successors`` follow the driving direction; ``left_neighbor``/``right_neighbor``
  are the adjacent lanes as seen by a driver of this lane, with ``*_same_direction`` telling whether
  that neighbour is driven the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from functools import cached_property
from typing import Any

import numpy as np
import shapely
from shapely.geometry import LineString, MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

from geovla_core.maps.geometry import (
    arc_lengths,
    as_polyline,
    drop_duplicate_points,
    interpolate,
    project_point,
    segment_headings,
)

__all__ = [
    "Area",
    "Crosswalk",
    "Intersection",
    "Lane",
    "LaneBoundary",
    "LineType",
    "RoadBoundary",
    "polygonal",
]


class LineType(str, Enum):
    """Kind of a lane or road boundary line."""

    SOLID = "solid"
    DASHED = "dashed"
    CURB = "curb"
    ROAD_BORDER = "road_border"
    VIRTUAL = "virtual"
    UNKNOWN = "unknown"

    @property
    def crossable(self) -> bool:
        """Whether a lane change across this line is allowed (dashed or virtual/unmarked)."""
        return self in (LineType.DASHED, LineType.VIRTUAL)


def polygonal(geom: BaseGeometry) -> Polygon | MultiPolygon:
    """Keep only the polygonal parts of ``geom`` (e.g. the output of ``shapely.make_valid``)."""
    if isinstance(geom, (Polygon, MultiPolygon)):
        return geom
    parts = [g for g in shapely.get_parts(geom) if isinstance(g, (Polygon, MultiPolygon))]
    if not parts:
        return Polygon()
    return shapely.union_all(parts)


@dataclass(eq=False)
class LaneBoundary:
    """A boundary polyline (N, 2) of a lane, in the lane's driving direction, with its line type."""

    points: np.ndarray
    line_type: LineType = LineType.UNKNOWN

    def __post_init__(self) -> None:
        self.points = drop_duplicate_points(as_polyline(self.points, what="boundary"))
        self.line_type = LineType(self.line_type)

    @cached_property
    def linestring(self) -> LineString:
        return LineString(self.points)

    @cached_property
    def arc(self) -> np.ndarray:
        return arc_lengths(self.points)

    @property
    def length(self) -> float:
        return float(self.arc[-1])

    def distance_to(self, xy: np.ndarray) -> float:
        """Distance from the point ``xy`` to this boundary line."""
        return project_point(self.points, xy, self.arc)[1]


@dataclass(eq=False)
class Lane:
    """One lane (CommonRoad lanelet, Lanelet2 lanelet, OpenDRIVE lane of one lane section).

    ``drivable`` is False for sidewalks, bicycle lanes and the like: they stay in the map (for rendering)
    but queries about the ego's road ignore them. ``road_id`` groups lanes of one carriageway piece when
    the source knows it (OpenDRIVE road, CommonRoad lanelets joined by adjacency); it helps to count
    the arms of a junction.
    """

    id: str
    centerline: np.ndarray
    left: LaneBoundary
    right: LaneBoundary
    speed_limit: float | None = None  # m/s
    lane_type: str = "driving"
    predecessors: list[str] = field(default_factory=list)
    successors: list[str] = field(default_factory=list)
    left_neighbor: str | None = None
    left_same_direction: bool = True
    right_neighbor: str | None = None
    right_same_direction: bool = True
    in_intersection: bool = False
    drivable: bool = True
    road_id: str | None = None
    attributes: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.id = str(self.id)
        self.centerline = drop_duplicate_points(as_polyline(self.centerline, what=f"lane {self.id} centerline"))
        self.predecessors = [str(p) for p in self.predecessors]
        self.successors = [str(s) for s in self.successors]
        self.left_neighbor = None if self.left_neighbor is None else str(self.left_neighbor)
        self.right_neighbor = None if self.right_neighbor is None else str(self.right_neighbor)
        if self.speed_limit is not None:
            self.speed_limit = float(self.speed_limit)
            if not np.isfinite(self.speed_limit) or self.speed_limit <= 0:
                raise ValueError(f"lane {self.id}: speed limit must be positive, got {self.speed_limit}")
        self.geometry_repaired = False

    # -- derived geometry ------------------------------------------------------------------------
    @cached_property
    def linestring(self) -> LineString:
        """The centerline as a shapely LineString."""
        return LineString(self.centerline)

    @cached_property
    def arc(self) -> np.ndarray:
        """Cumulative arc length at each centerline vertex."""
        return arc_lengths(self.centerline)

    @property
    def length(self) -> float:
        """Centerline length in metres."""
        return float(self.arc[-1])

    @cached_property
    def polygon(self) -> Polygon | MultiPolygon:
        """Area between the two boundaries; repaired with ``make_valid`` if the ring self-intersects
        (``geometry_repaired`` is then True and the map warns, naming this lane)."""
        ring = np.vstack([self.left.points, self.right.points[::-1]])
        poly = Polygon(ring)
        if not poly.is_valid:
            poly = polygonal(shapely.make_valid(poly))
            self.geometry_repaired = True
        return poly

    def point_at(self, s: np.ndarray | float) -> np.ndarray:
        """Centerline point(s) at arc length ``s``."""
        return interpolate(self.centerline, s, self.arc)

    @cached_property
    def segment_headings(self) -> np.ndarray:
        """Heading (rad) of each centerline segment."""
        return segment_headings(self.centerline)

    def heading_at(self, s: np.ndarray | float) -> np.ndarray | float:
        """Centerline heading (rad) at arc length ``s`` (that of the segment containing it)."""
        s_arr = np.atleast_1d(np.asarray(s, dtype=np.float64))
        idx = np.clip(np.searchsorted(self.arc, s_arr, side="right") - 1, 0, len(self.centerline) - 2)
        h = self.segment_headings[idx]
        return float(h[0]) if np.ndim(s) == 0 else h

    def locate(self, xy: np.ndarray) -> tuple[float, float, float]:
        """``(s, lateral_offset, heading)`` of the point ``xy`` (2,) against the centerline, in one
        numpy pass: arc length of the closest point, signed offset (+ left), and that segment's heading."""
        s, _, lat, seg = project_point(self.centerline, xy, self.arc)
        return s, lat, float(self.segment_headings[seg])

    def project(self, xy: np.ndarray) -> np.ndarray | float:
        """Arc length of the closest centerline point to ``xy`` ((2,) or (M, 2))."""
        xy = np.asarray(xy, dtype=np.float64)
        if xy.ndim == 1:
            return project_point(self.centerline, xy, self.arc)[0]
        return shapely.line_locate_point(self.linestring, shapely.points(xy))

    def lateral_offset(self, xy: np.ndarray) -> np.ndarray | float:
        """Signed distance of ``xy`` from the centerline, positive to the left of the driving direction."""
        xy = np.asarray(xy, dtype=np.float64)
        if xy.ndim == 1:
            return project_point(self.centerline, xy, self.arc)[2]
        s = self.project(xy)
        foot = self.point_at(s)
        h = self.heading_at(s)
        d = xy - foot
        return np.cos(h) * d[..., 1] - np.sin(h) * d[..., 0]

    def width_at(self, s: np.ndarray | float) -> np.ndarray | float:
        """Lane width at arc length ``s``: distance from the centerline point to each boundary, summed."""
        pts = shapely.points(self.point_at(s))
        w = shapely.distance(pts, self.left.linestring) + shapely.distance(pts, self.right.linestring)
        return float(w) if np.ndim(s) == 0 else np.asarray(w)

    @cached_property
    def width(self) -> float:
        """Mean width, sampled every metre or so along the centerline (at most 64 samples)."""
        n = int(np.clip(np.ceil(self.length), 2, 64))
        return float(np.mean(self.width_at(np.linspace(0.0, self.length, n))))

    @property
    def start(self) -> np.ndarray:
        return self.centerline[0]

    @property
    def end(self) -> np.ndarray:
        return self.centerline[-1]


@dataclass(eq=False)
class Intersection:
    """A junction: the lanes inside it and, when the source knows them, the incoming lanes per arm.

    ``incoming`` holds one tuple of lane ids per approach arm (CommonRoad ``<incoming>``, OpenDRIVE
    incoming road); when empty the queries infer the arms from the lane graph. ``polygon`` may be
    None: the map then fills it with the union of the member lanes.
    """

    id: str
    lane_ids: tuple[str, ...]
    polygon: Polygon | MultiPolygon | None = None
    incoming: tuple[tuple[str, ...], ...] = ()
    attributes: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.id = str(self.id)
        self.lane_ids = tuple(str(i) for i in self.lane_ids)
        self.incoming = tuple(tuple(str(i) for i in arm) for arm in self.incoming)


@dataclass(eq=False)
class Crosswalk:
    """A pedestrian crossing area."""

    id: str
    polygon: Polygon | MultiPolygon

    def __post_init__(self) -> None:
        self.id = str(self.id)


@dataclass(eq=False)
class RoadBoundary:
    """A road edge or other boundary polyline that is not tied to one lane (e.g. a Lanelet2 curb)."""

    id: str
    points: np.ndarray
    line_type: LineType = LineType.ROAD_BORDER

    def __post_init__(self) -> None:
        self.id = str(self.id)
        self.points = drop_duplicate_points(as_polyline(self.points, what=f"boundary {self.id}"))
        self.line_type = LineType(self.line_type)

    @cached_property
    def linestring(self) -> LineString:
        return LineString(self.points)


@dataclass(eq=False)
class Area:
    """Any other mapped area (parking, walkway, keep-out, ...); ``area_type`` is the source's word."""

    id: str
    polygon: Polygon | MultiPolygon
    area_type: str = "unknown"
    attributes: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.id = str(self.id)
