"""Geometry queries at an ego pose: which lane the ego is in and what lies beside it.

All functions take a :class:`RoadMap` and a pose ``(x, y, heading)`` in map coordinates. The ego
lane is found once by :func:`ego_lane` and can be passed on as ``match`` to the other queries.
Junctions, merges/splits and manoeuvres are in :mod:`geovla_core.maps.junctions`, the road shape
ahead in :mod:`geovla_core.maps.shape`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely

from geovla_core.maps.geometry import Pose, wrap_angle
from geovla_core.maps.model import Lane, LineType

if TYPE_CHECKING:
    from geovla_core.maps.roadmap import RoadMap

__all__ = [
    "BoundaryDistances",
    "LaneMatch",
    "LanePosition",
    "boundary_distances",
    "boundary_line_types",
    "ego_lane",
    "lane_position",
    "lateral_chain",
]

MAX_LANE_WIDTH = 12.0
"""Widest lane assumed when searching the spatial index around a point (m)."""

MAX_HEADING_ERROR = np.deg2rad(60.0)
"""A lane is the ego's only if its direction is within this angle of the ego heading."""


@dataclass(frozen=True)
class LaneMatch:
    """The ego lane: id, arc length ``s`` of the ego along its centerline, signed lateral offset
    (m, + left), heading error (rad, ego minus lane), and whether the ego is inside its polygon."""

    lane_id: str
    s: float
    lateral_offset: float
    heading_error: float
    inside: bool


def ego_lane(rmap: RoadMap, pose: Pose, *, max_distance: float = 3.0,
             max_heading_error: float = MAX_HEADING_ERROR) -> LaneMatch | None:
    """The drivable lane the ego at ``pose`` is driving in, or None when off-road / wrong-way.

    Candidates are the drivable lanes that contain the ego point or whose centerline is within
    ``max_distance`` plus half the lane's mean width of it, and
    whose direction at the ego's projection is within ``max_heading_error`` of its heading. Lanes
    containing the point win over nearby ones; among those the smallest heading error wins (this
    separates overlapping turn lanes in a junction), then the smallest lateral offset.
    """
    if not rmap.lanes:
        return None
    x, y = float(pose[0]), float(pose[1])
    near = rmap.locate_near((x, y), max_distance + 0.5 * MAX_LANE_WIDTH)
    if len(near["lane"]) == 0:
        return None
    err = np.asarray(wrap_angle(float(pose[2]) - near["heading"]))
    inside = shapely.intersects_xy(rmap._lane_polygons[near["lane"]], x, y)
    best: tuple | None = None
    for k, i in enumerate(near["lane"]):
        lane = rmap.lanes[rmap.lane_ids[i]]
        if not lane.drivable or abs(err[k]) > max_heading_error:
            continue
        off = float(near["lateral"][k])
        if not inside[k] and abs(off) - 0.5 * lane.width > max_distance:
            continue
        # rank: inside first, then heading error in 5-degree bins, then |offset|
        key = (not inside[k], round(abs(err[k]) / np.deg2rad(5.0)), abs(off), lane.id)
        if best is None or key < best[0]:
            best = (key, LaneMatch(lane.id, float(near["s"][k]), off, float(err[k]), bool(inside[k])))
    return None if best is None else best[1]


def lateral_chain(rmap: RoadMap, lane_id: str, side: str, *, same_direction_only: bool,
                  drivable_only: bool = True) -> list[tuple[str, str]]:
    """Lanes beside ``lane_id`` towards ``side`` (``"left"``/``"right"`` as seen by its driver), nearest
    first, as ``(lane_id, own_side)`` where ``own_side`` is the neighbour's own side that faces away
    from the start lane (it flips when crossing to an opposite-direction lane)."""
    if side not in ("left", "right"):
        raise ValueError(f"side must be left or right, got {side!r}")
    out: list[tuple[str, str]] = []
    seen = {lane_id}
    cur, cur_side = rmap.lanes[lane_id], side
    while True:
        nb = cur.left_neighbor if cur_side == "left" else cur.right_neighbor
        same = cur.left_same_direction if cur_side == "left" else cur.right_same_direction
        if nb is None or nb in seen:
            break
        if same_direction_only and not same:
            break
        nxt = rmap.lanes[nb]
        if drivable_only and not nxt.drivable:
            break
        if not same:
            cur_side = "right" if cur_side == "left" else "left"
        seen.add(nb)
        out.append((nb, cur_side))
        cur = nxt
    return out


@dataclass(frozen=True)
class LanePosition:
    """Lanes in the ego's direction and the ego lane's place among them (1 = leftmost/rightmost)."""

    lane_count: int
    index_from_left: int
    index_from_right: int
    lane_ids_left_to_right: tuple[str, ...]


def lane_position(rmap: RoadMap, lane_id: str) -> LanePosition:
    """Count the same-direction lanes side by side with ``lane_id`` (through neighbour links)."""
    left = [lid for lid, _ in lateral_chain(rmap, lane_id, "left", same_direction_only=True)]
    right = [lid for lid, _ in lateral_chain(rmap, lane_id, "right", same_direction_only=True)]
    order = tuple(reversed(left)) + (lane_id,) + tuple(right)
    return LanePosition(len(order), len(left) + 1, len(right) + 1, order)


def boundary_line_types(rmap: RoadMap, lane_id: str) -> tuple[LineType, LineType]:
    """``(left, right)`` line types of the lane's own boundaries."""
    lane = rmap.lane(lane_id)
    return lane.left.line_type, lane.right.line_type


@dataclass(frozen=True)
class BoundaryDistances:
    """Lateral distances (m) from the ego point: to the ego lane's left/right boundary lines, to the
    left/right road edge (the outer bound of the last drivable lane across, either direction), and
    the ego lane's width at the ego's arc length."""

    to_left_lane_boundary: float
    to_right_lane_boundary: float
    to_left_road_edge: float
    to_right_road_edge: float
    lane_width: float


def _outer_bound(lane: Lane, own_side: str):
    return lane.left if own_side == "left" else lane.right


def boundary_distances(rmap: RoadMap, pose: Pose, match: LaneMatch | None = None) -> BoundaryDistances | None:
    """Distances to lane lines and road edges at ``pose``; None when the ego is in no lane."""
    match = match or ego_lane(rmap, pose)
    if match is None:
        return None
    lane = rmap.lanes[match.lane_id]
    xy = np.asarray(pose[:2], dtype=np.float64)
    edges = []
    for side in ("left", "right"):
        chain = lateral_chain(rmap, lane.id, side, same_direction_only=False)
        outer = _outer_bound(rmap.lanes[chain[-1][0]], chain[-1][1]) if chain else _outer_bound(lane, side)
        edges.append(outer.distance_to(xy))
    return BoundaryDistances(
        to_left_lane_boundary=lane.left.distance_to(xy),
        to_right_lane_boundary=lane.right.distance_to(xy),
        to_left_road_edge=edges[0],
        to_right_road_edge=edges[1],
        lane_width=float(lane.width_at(match.s)),
    )
