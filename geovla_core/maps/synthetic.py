"""Hand-built road maps with known answers, for tests, examples and Geo-QA sanity checks.

Right-hand traffic throughout. Every builder returns a validated :class:`RoadMap` whose facts
(lane count, radius, junction arms, split) follow from its arguments.
"""

from __future__ import annotations

import numpy as np

from geovla_core.maps.model import Intersection, Lane, LaneBoundary, LineType
from geovla_core.maps.roadmap import RoadMap

__all__ = ["arc_road", "junction", "lane_from_centerline", "merge_road", "offset_polyline", "split_road", "straight_road"]


def offset_polyline(points: np.ndarray, offset: float) -> np.ndarray:
    """Parallel polyline ``offset`` m to the left (+) or right (-): each vertex moves along the
    bisector of its two segments by ``offset / cos(half the turn)`` (a mitre join), so every offset
    segment lies exactly ``offset`` from its original."""
    p = np.asarray(points, dtype=np.float64)
    d = np.diff(p, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t = np.vstack([d[:1], d[:-1] + d[1:], d[-1:]])
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    n = np.column_stack([-t[:, 1], t[:, 0]])
    cos_half = np.ones(len(p))
    cos_half[1:-1] = np.clip(np.einsum("ij,ij->i", t[1:-1], d[1:]), 1e-3, 1.0)  # keep the offset distance
    return p + (offset / cos_half)[:, None] * n


def lane_from_centerline(lane_id: str, centerline: np.ndarray, width: float = 3.5,
                         left_type: LineType = LineType.DASHED, right_type: LineType = LineType.DASHED,
                         **kw) -> Lane:
    c = np.asarray(centerline, dtype=np.float64)
    return Lane(lane_id, c, LaneBoundary(offset_polyline(c, width / 2), left_type),
                LaneBoundary(offset_polyline(c, -width / 2), right_type), **kw)


def _line(p0, heading: float, length: float, n: int = 21) -> np.ndarray:
    s = np.linspace(0.0, length, n)
    return np.asarray(p0, dtype=float) + s[:, None] * np.array([np.cos(heading), np.sin(heading)])


def straight_road(n_lanes: int = 3, length: float = 200.0, width: float = 3.5, *, opposite_lanes: int = 0,
                  heading: float = 0.0, origin: tuple[float, float] = (0.0, 0.0), speed_limit: float | None = None,
                  name: str = "straight") -> RoadMap:
    """``n_lanes`` lanes ``"L0"`` (leftmost) .. driving along ``heading`` from ``origin`` (the right edge
    of the road starts there), and ``opposite_lanes`` lanes ``"O0"`` (nearest the centre line) .. on
    their left. Outer lines solid, lines between same-direction lanes dashed, centre line solid."""
    lanes: list[Lane] = []
    u = np.array([np.cos(heading), np.sin(heading)])
    n = np.array([-u[1], u[0]])
    o = np.asarray(origin, dtype=float)
    for i in range(n_lanes):
        y = (n_lanes - i - 0.5) * width
        left_t = LineType.SOLID if i == 0 else LineType.DASHED
        right_t = LineType.SOLID if i == n_lanes - 1 else LineType.DASHED
        kw = {"speed_limit": speed_limit, "road_id": "road", "left_neighbor": None, "right_neighbor": None}
        if i > 0:
            kw["left_neighbor"] = f"L{i - 1}"
        elif opposite_lanes:
            kw["left_neighbor"], kw["left_same_direction"] = "O0", False
        if i < n_lanes - 1:
            kw["right_neighbor"] = f"L{i + 1}"
        lanes.append(lane_from_centerline(f"L{i}", _line(o + y * n, heading, length), width, left_t, right_t, **kw))
    for j in range(opposite_lanes):
        y = n_lanes * width + (j + 0.5) * width
        start = o + y * n + length * u
        left_t = LineType.SOLID if j == 0 else LineType.DASHED
        right_t = LineType.SOLID if j == opposite_lanes - 1 else LineType.DASHED
        kw = {"speed_limit": speed_limit, "road_id": "road"}
        kw["left_neighbor"], kw["left_same_direction"] = (f"O{j - 1}", True) if j > 0 else ("L0", False)
        if j < opposite_lanes - 1:
            kw["right_neighbor"] = f"O{j + 1}"
        lanes.append(lane_from_centerline(f"O{j}", _line(start, heading + np.pi, length), width, left_t, right_t, **kw))
    return RoadMap(name, "synthetic", None, lanes)


def arc_road(radius: float, angle: float, *, n_lanes: int = 1, width: float = 3.5, lead_in: float = 0.0,
             step: float = 0.5, name: str = "arc") -> RoadMap:
    """A road whose lane ``"A"`` (leftmost of ``n_lanes``; the others ``"A1"``, ...) follows a circular
    arc of centerline ``radius`` turning by ``angle`` rad (+ left). With ``lead_in`` > 0 a straight
    lane ``"S"`` of that length comes first."""
    sign = 1.0 if angle >= 0 else -1.0
    m = max(int(np.ceil(radius * abs(angle) / step)), 8)
    t = np.linspace(0.0, abs(angle), m + 1)
    lanes = []
    for i in range(n_lanes):
        r = radius - sign * i * width  # lanes further right sit outside a left curve
        centre = np.array([0.0, sign * radius])
        pts = centre + np.column_stack([r * np.sin(t), -sign * r * np.cos(t)])
        lid = "A" if i == 0 else f"A{i}"
        kw = {"road_id": "arc", "left_neighbor": None if i == 0 else ("A" if i == 1 else f"A{i - 1}"),
                  "right_neighbor": f"A{i + 1}" if i < n_lanes - 1 else None,
                  "predecessors": ["S"] if (lead_in > 0 and i == 0) else []}
        lanes.append(lane_from_centerline(lid, pts, width, **kw))
    if lead_in > 0:
        lanes.append(lane_from_centerline("S", _line((-lead_in, 0.0), 0.0, lead_in), width, successors=["A"]))
    return RoadMap(name, "synthetic", None, lanes)


def _bezier(p0, h0, p3, h3, n: int = 30) -> np.ndarray:
    c = 0.45 * float(np.linalg.norm(np.asarray(p3) - np.asarray(p0)))
    p1 = np.asarray(p0) + c * np.array([np.cos(h0), np.sin(h0)])
    p2 = np.asarray(p3) - c * np.array([np.cos(h3), np.sin(h3)])
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t ** 2 * p2 + t ** 3 * p3


def junction(bearings: tuple[float, ...] = (0.0, np.pi / 2, np.pi, -np.pi / 2), *, radius: float = 10.0,
             arm_length: float = 60.0, width: float = 3.5, name: str = "junction") -> RoadMap:
    """A junction with one two-way road per bearing (4 bearings: four-way; 3: T or Y). Arm ``k`` has
    an incoming lane ``"in{k}"`` and an outgoing lane ``"out{k}"``; connector ``"c{k}_{j}"`` leads from
    ``in{k}`` to ``out{j}`` for every other arm. The Intersection ``"J"`` lists the connectors and one
    incoming group per arm."""
    lanes: list[Lane] = []
    conns: list[str] = []
    ends = {}
    for k, b in enumerate(bearings):
        u = np.array([np.cos(b), np.sin(b)])
        nrm = np.array([-u[1], u[0]])
        far, near = (radius + arm_length) * u, radius * u
        inc = np.linspace(far, near, 21) + 0.5 * width * nrm
        out = np.linspace(near, far, 21) - 0.5 * width * nrm
        ends[k] = (inc[-1], b + np.pi, out[0], b)
        solid = LineType.SOLID
        lanes.append(lane_from_centerline(f"in{k}", inc, width, solid, solid, left_neighbor=f"out{k}",
                                          left_same_direction=False, road_id=f"arm{k}"))
        lanes.append(lane_from_centerline(f"out{k}", out, width, solid, solid, left_neighbor=f"in{k}",
                                          left_same_direction=False, road_id=f"arm{k}"))
    for k in range(len(bearings)):
        for j in range(len(bearings)):
            if j == k:
                continue
            p0, h0, _, _ = ends[k]
            _, _, p3, h3 = ends[j]
            cid = f"c{k}_{j}"
            lanes.append(lane_from_centerline(cid, _bezier(p0, h0, p3, h3), width, LineType.VIRTUAL, LineType.VIRTUAL,
                                              predecessors=[f"in{k}"], successors=[f"out{j}"], in_intersection=True))
            conns.append(cid)
    by_id = {lane.id: lane for lane in lanes}
    for cid in conns:
        k, j = cid[1:].split("_")
        by_id[f"in{k}"].successors.append(cid)
        by_id[f"out{j}"].predecessors.append(cid)
    inter = Intersection("J", tuple(conns), None, tuple((f"in{k}",) for k in range(len(bearings))))
    return RoadMap(name, "synthetic", None, lanes, [inter])


def split_road(length: float = 100.0, width: float = 3.5, *, branch_angle: float = -np.pi / 6,
               name: str = "split") -> RoadMap:
    """Lane ``"A"`` (along +x from the origin) splits into ``"B"`` (straight on) and ``"C"`` (branching
    off by ``branch_angle``, default 30 degrees to the right)."""
    a = lane_from_centerline("A", _line((0.0, 0.0), 0.0, length), width, successors=["B", "C"])
    b = lane_from_centerline("B", _line((length, 0.0), 0.0, length), width, predecessors=["A"])
    c_pts = _bezier(np.array([length, 0.0]), 0.0,
                    np.array([length, 0.0]) + length * np.array([np.cos(branch_angle), np.sin(branch_angle)]),
                    branch_angle)
    c = lane_from_centerline("C", c_pts, width, predecessors=["A"])
    return RoadMap(name, "synthetic", None, [a, b, c])


def merge_road(length: float = 100.0, width: float = 3.5, *, name: str = "merge") -> RoadMap:
    """Lanes ``"A"`` (along +x) and ``"R"`` (a ramp joining from the right at 30 degrees) both lead
    into ``"M"``, which has the two predecessors."""
    a = lane_from_centerline("A", _line((0.0, 0.0), 0.0, length), width, successors=["M"])
    start = np.array([length, 0.0]) - length * np.array([np.cos(-np.pi / 6), np.sin(-np.pi / 6)])
    r = lane_from_centerline("R", _bezier(start, np.pi / 6, np.array([length, 0.0]), 0.0), width, successors=["M"])
    m = lane_from_centerline("M", _line((length, 0.0), 0.0, length), width, predecessors=["A", "R"])
    return RoadMap(name, "synthetic", None, [a, r, m])
