"""Cropping a road map to a disc around an ego pose and moving it into the ego frame.

:meth:`RoadMap.view <geovla_core.maps.roadmap.RoadMap.view>` builds the new map from the parts made here, so
this module never needs the map class (imports run one way: ``roadmap`` -> ``view``)."""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np
import shapely
from shapely.geometry import LineString, Point

from geovla_core.maps.geometry import Pose, substring, to_ego
from geovla_core.maps.model import (
    Area,
    Crosswalk,
    Intersection,
    Lane,
    LaneBoundary,
    RoadBoundary,
    polygonal,
)

__all__ = ["CroppedParts", "crop_to_ego"]


class _Map(Protocol):
    """What cropping reads of a :class:`~geovla_core.maps.roadmap.RoadMap`."""

    name: str
    tree: Any
    lane_ids: list[str]
    lanes: dict[str, Lane]
    intersections: dict[str, Intersection]
    crosswalks: dict[str, Crosswalk]
    boundaries: dict[str, RoadBoundary]
    areas: dict[str, Area]
    metadata: dict[str, Any]


class CroppedParts(NamedTuple):
    """The contents of a cropped map, in the order of ``RoadMap``'s constructor after its path."""

    lanes: dict[str, Lane]
    intersections: list[Intersection]
    crosswalks: list[Crosswalk]
    boundaries: list[RoadBoundary]
    areas: list[Area]
    metadata: dict[str, Any]


def _ego_geom(geom, pose: Pose):
    return shapely.transform(geom, lambda pts: to_ego(pts, pose))


def _cut_lane(lane: Lane, disc, pose: Pose) -> Lane | None:
    inside = lane.polygon.intersection(disc)
    if inside.is_empty or inside.area <= 1e-9:
        return None
    verts = shapely.get_coordinates(inside)
    s = lane.project(verts)
    s0, s1 = float(np.min(s)), float(np.max(s))
    if s1 - s0 < 1e-3:
        return None
    center = substring(lane.centerline, s0, s1, lane.arc)
    bounds = []
    for b in (lane.left, lane.right):
        ends = shapely.line_locate_point(b.linestring, shapely.points(center[[0, -1]]))
        bs = substring(b.points, float(ends[0]), float(ends[1]))
        if np.linalg.norm(bs[-1] - bs[0]) < 1e-6:
            bs = b.points
        bounds.append(LaneBoundary(to_ego(bs, pose), b.line_type))
    return Lane(
        id=lane.id,
        centerline=to_ego(center, pose),
        left=bounds[0],
        right=bounds[1],
        speed_limit=lane.speed_limit,
        lane_type=lane.lane_type,
        predecessors=list(lane.predecessors),
        successors=list(lane.successors),
        left_neighbor=lane.left_neighbor,
        left_same_direction=lane.left_same_direction,
        right_neighbor=lane.right_neighbor,
        right_same_direction=lane.right_same_direction,
        in_intersection=lane.in_intersection,
        drivable=lane.drivable,
        road_id=lane.road_id,
        attributes=dict(lane.attributes, s_offset=s0),
    )


def crop_to_ego(rmap: _Map, pose: Pose, radius: float) -> CroppedParts:
    """The parts of :meth:`RoadMap.view <geovla_core.maps.roadmap.RoadMap.view>`. Each kept lane's
    ``attributes["s_offset"]`` is where its cropped centerline starts along the original one."""
    if not radius > 0:
        raise ValueError(f"view radius must be positive, got {radius}")
    disc = Point(pose[0], pose[1]).buffer(float(radius), quad_segs=32)
    lanes: dict[str, Lane] = {}
    for i in np.sort(rmap.tree.query(disc, predicate="intersects")):
        cut = _cut_lane(rmap.lanes[rmap.lane_ids[i]], disc, pose)
        if cut is not None:
            lanes[cut.id] = cut
    for lane in lanes.values():
        lane.predecessors = [p for p in lane.predecessors if p in lanes]
        lane.successors = [p for p in lane.successors if p in lanes]
        if lane.left_neighbor not in lanes:
            lane.left_neighbor = None
        if lane.right_neighbor not in lanes:
            lane.right_neighbor = None
    inters = []
    for inter in rmap.intersections.values():
        members = tuple(i for i in inter.lane_ids if i in lanes)
        poly = polygonal(inter.polygon.intersection(disc)) if inter.polygon is not None else None
        if members or (poly is not None and not poly.is_empty):
            arms = tuple(a for a in (tuple(i for i in arm if i in lanes) for arm in inter.incoming) if a)
            inters.append(Intersection(inter.id, members, _ego_geom(poly, pose) if poly is not None else None,
                                       arms, dict(inter.attributes, n_arms=len(inter.incoming))))
    crosswalks = [
        Crosswalk(c.id, _ego_geom(polygonal(c.polygon.intersection(disc)), pose))
        for c in rmap.crosswalks.values()
        if c.polygon.intersects(disc)
    ]
    areas = [
        Area(a.id, _ego_geom(polygonal(a.polygon.intersection(disc)), pose), a.area_type, dict(a.attributes))
        for a in rmap.areas.values()
        if a.polygon.intersects(disc)
    ]
    boundaries = []
    for b in rmap.boundaries.values():
        cut = b.linestring.intersection(disc)
        parts = [g for g in shapely.get_parts(cut) if isinstance(g, LineString) and g.length > 0]
        for k, part in enumerate(parts):
            bid = b.id if len(parts) == 1 else f"{b.id}:{k}"
            boundaries.append(RoadBoundary(bid, to_ego(shapely.get_coordinates(part), pose), b.line_type))
    meta = dict(rmap.metadata, view_of=rmap.name, view_pose=tuple(map(float, pose)), view_radius=float(radius))
    return CroppedParts(lanes, inters, crosswalks, boundaries, areas, meta)
