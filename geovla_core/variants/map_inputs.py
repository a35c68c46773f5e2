"""What the Table 2 variants read from the scene's HD map, in the ego frame (numpy only).

* :func:`map_polylines`: the HD-map encoder's input, queried at inference: the lanes around the ego as
  centerline / left boundary / right boundary polylines with their line type and their connectivity to
  the ego lane (successor, predecessor, left or right neighbour, in a junction).
* :func:`lane_labels`: the lane-detection branch's training labels: the ego lane ahead (followed into
  its straightest successor) at fixed distances, as ego-frame points with the lane's half width.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..maps.queries import ego_lane
from ..scenes.frames import world_to_ego_points

POLYLINE_KINDS = ("centerline", "left", "right")
POLYLINE_FEATURES = 10  # kind one-hot (3), crossable line, ego lane, successor, predecessor, left / right neighbour, junction


def _resample(points: np.ndarray, n: int) -> np.ndarray:
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 1e-9:
        return np.repeat(points[:1], n, axis=0)
    t = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])])


def map_polylines(rmap: Any, pose: np.ndarray, radius: float, max_polylines: int, points: int) -> tuple[np.ndarray, np.ndarray]:
    """``(max_polylines, points, 2 + POLYLINE_FEATURES)`` ego-frame polylines (xy divided by ``radius``, then
    the polyline's features on every point) and the ``(max_polylines,)`` validity mask; nearest first."""
    from shapely.geometry import Point

    out = np.zeros((max_polylines, points, 2 + POLYLINE_FEATURES), np.float32)
    mask = np.zeros(max_polylines, np.float32)
    match = ego_lane(rmap, pose)
    ego = rmap.lanes[match.lane_id] if match is not None else None
    related = {}
    if ego is not None:
        related = {**{i: 3 for i in ego.successors}, **{i: 4 for i in ego.predecessors}}
        if ego.left_neighbor:
            related[ego.left_neighbor] = 5
        if ego.right_neighbor:
            related[ego.right_neighbor] = 6
    disc = Point(float(pose[0]), float(pose[1])).buffer(radius)
    items = []
    for i in np.sort(rmap.tree.query(disc, predicate="intersects")):
        lane = rmap.lanes[rmap.lane_ids[i]]
        if not lane.drivable:
            continue
        for k, name in enumerate(POLYLINE_KINDS):
            pts = lane.centerline if name == "centerline" else getattr(lane, name).points
            local = world_to_ego_points(np.asarray(pts, dtype=np.float64), pose)
            inside = np.linalg.norm(local, axis=1) <= radius
            if inside.sum() < 2:
                continue
            local = local[inside]
            feats = np.zeros(POLYLINE_FEATURES, np.float32)
            feats[k] = 1.0
            if name != "centerline":
                feats[3] = float(getattr(lane, name).line_type.crossable)
            if ego is not None and lane.id == ego.id:
                feats[4] = 1.0
            if lane.id in related:
                feats[related[lane.id] + 2] = 1.0
            feats[9] = float(lane.in_intersection)
            items.append((float(np.linalg.norm(local, axis=1).min()), _resample(local, points), feats))
    items.sort(key=lambda it: it[0])
    for j, (_, xy, feats) in enumerate(items[:max_polylines]):
        out[j, :, :2] = xy / radius
        out[j, :, 2:] = feats
        mask[j] = 1.0
    return out, mask


def lane_labels(rmap: Any, pose: np.ndarray, stations: np.ndarray) -> tuple[np.ndarray, float]:
    """``(len(stations), 3)``: ego-frame x, y of the ego lane's centre ``stations`` metres ahead along it (into
    its straightest successor past its end) and its half width there; and 1.0, or zeros and 0.0 when the
    ego is in no lane."""
    out = np.zeros((len(stations), 3), np.float32)
    match = ego_lane(rmap, pose)
    if match is None:
        return out, 0.0
    lane, s0 = rmap.lanes[match.lane_id], match.s
    chain = [(lane, s0)]
    total = lane.length - s0
    while total < float(np.max(stations)) and chain[-1][0].successors and len(chain) < 8:
        last = chain[-1][0]
        succ = [rmap.lanes[i] for i in last.successors if i in rmap.lanes]
        if not succ:
            break
        end_heading = float(last.heading_at(last.length))
        nxt = min(succ, key=lambda ln: abs(np.angle(np.exp(1j * (float(ln.heading_at(0.0)) - end_heading)))))
        chain.append((nxt, 0.0))
        total += nxt.length
    for k, d in enumerate(stations):
        remaining = float(d)
        for ln, start in chain:
            if start + remaining <= ln.length or ln is chain[-1][0]:
                s = min(start + remaining, ln.length)
                xy = world_to_ego_points(np.asarray(ln.point_at(s), dtype=np.float64)[None], pose)[0]
                out[k] = (xy[0], xy[1], 0.5 * float(ln.width_at(s)))
                break
            remaining -= ln.length - start
    return out, 1.0
