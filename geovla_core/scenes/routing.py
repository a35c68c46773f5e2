"""Routes over a RoadMap's lane graph, as the dense paths vehicles drive.

A :class:`LanePath` is a polyline resampled every ``STEP_M`` metre along a chain of lanes (optionally
with a lane change blended in), with per-sample heading, curvature, speed limit and lane id. The
samplers here pick chains for the maneuvers the generator wants: straight driving, turns (lanes whose
heading changes by more than ``TURN_DEG``, typically through intersections), lane changes to a
same-direction neighbour, and merges (into a lane with several predecessors, or out of a lane that ends
beside a neighbour). Map queries the maps package does not offer (random walks, chain geometry) live
here rather than in ``maps/``.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np

from geovla_core.maps import RoadMap
from geovla_core.maps.geometry import arc_lengths, concat_polylines

from .frames import wrap_angle

__all__ = ["STEP_M", "TURN_DEG", "LanePath", "lane_turn", "random_chain_forward", "random_chain_backward",
           "chain_path", "cached_chain_path", "locate_on_line", "lane_change_path", "maneuver_candidates"]

STEP_M = 1.0
TURN_DEG = 35.0


@dataclass
class LanePath:
    """A drivable path sampled every :data:`STEP_M` metres.

    ``points`` (K, 2), ``heading`` (K,), ``curvature`` (K,) 1/m (smoothed over about 5 m),
    ``speed_limit`` (K,) m/s (NaN where the map has none), ``lane_index`` (K,) into ``lane_ids``.
    """

    points: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    speed_limit: np.ndarray
    lane_ids: list[str]
    lane_index: np.ndarray

    @property
    def length(self) -> float:
        return (len(self.points) - 1) * STEP_M

    def at(self, s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Points (.., 2) and headings at arc length(s) ``s`` (linear; extrapolated straight past the ends)."""
        s = np.asarray(s, dtype=np.float64)
        k = np.clip(np.floor(s / STEP_M).astype(int), 0, len(self.points) - 2)
        f = (s / STEP_M - k)[..., None]
        p = self.points[k] * (1 - f) + self.points[k + 1] * f
        dh = wrap_angle(self.heading[k + 1] - self.heading[k])
        h = wrap_angle(self.heading[k] + np.clip(f[..., 0], 0, 1) * dh)
        return p, h

    def point_at(self, s: float) -> np.ndarray:
        """``at(s)[0]`` for one arc length: the same arithmetic without the array overhead."""
        k = min(max(math.floor(s / STEP_M), 0), len(self.points) - 2)
        f = s / STEP_M - k
        return self.points[k] * (1 - f) + self.points[k + 1] * f

    def lanes_between(self, s0: float, s1: float) -> list[str]:
        """Lane ids traversed between arc lengths ``s0`` and ``s1``, in order."""
        k0 = int(np.clip(s0 // STEP_M, 0, len(self.points) - 1))
        k1 = int(np.clip(s1 // STEP_M, 0, len(self.points) - 1))
        out: list[str] = []
        for i in self.lane_index[k0:k1 + 1]:
            if not out or out[-1] != self.lane_ids[i]:
                out.append(self.lane_ids[i])
        return out


def lane_turn(rmap: RoadMap, lane_id: str) -> float:
    """Heading change (rad, + = left) from the start to the end of a lane."""
    lane = rmap.lanes[lane_id]
    h = lane.heading_at(np.array([0.0, lane.length]))
    return float(wrap_angle(h[1] - h[0]))


def _drivable(rmap: RoadMap, ids) -> list[str]:
    return [i for i in ids if rmap.lanes[i].drivable]


def random_chain_forward(rmap: RoadMap, start: str, length: float, rng: np.random.Generator,
                         first: list[str] | None = None) -> list[str]:
    """``first`` (or ``[start]``) extended through random successors until it covers ``length`` metres."""
    chain = list(first or [start])
    total = sum(rmap.lanes[i].length for i in chain)
    seen = set(chain)
    while total < length:
        succ = [s for s in _drivable(rmap, rmap.lanes[chain[-1]].successors) if s not in seen]
        if not succ:
            break
        nxt = succ[int(rng.integers(len(succ)))]
        chain.append(nxt)
        seen.add(nxt)
        total += rmap.lanes[nxt].length
    return chain


def random_chain_backward(rmap: RoadMap, start: str, length: float, rng: np.random.Generator) -> list[str]:
    """Random predecessors of ``start`` (oldest first, ``start`` excluded) covering ``length`` metres."""
    chain: list[str] = []
    total = 0.0
    seen = {start}
    cur = start
    while total < length:
        pred = [p for p in _drivable(rmap, rmap.lanes[cur].predecessors) if p not in seen]
        if not pred:
            break
        cur = pred[int(rng.integers(len(pred)))]
        chain.insert(0, cur)
        seen.add(cur)
        total += rmap.lanes[cur].length
    return chain


def _resample_with_lanes(parts: list[np.ndarray], lane_of_part: list[int]) -> tuple[np.ndarray, np.ndarray]:
    line = concat_polylines(parts)
    cum = arc_lengths(line)
    n = max(int(np.floor(cum[-1] / STEP_M)) + 1, 2)
    s = np.arange(n) * STEP_M
    pts = np.column_stack([np.interp(s, cum, line[:, 0]), np.interp(s, cum, line[:, 1])])
    ends = np.cumsum([arc_lengths(p)[-1] for p in parts])
    idx = np.minimum(np.searchsorted(ends, s, side="right"), len(parts) - 1)
    return pts, np.asarray(lane_of_part)[idx]


def _finish(rmap: RoadMap, pts: np.ndarray, lane_ids: list[str], lane_index: np.ndarray) -> LanePath:
    d = np.diff(pts, axis=0)
    seg_h = np.arctan2(d[:, 1], d[:, 0])
    heading = np.concatenate([seg_h, seg_h[-1:]])
    uh = np.unwrap(heading)
    kappa = np.gradient(uh, STEP_M) if len(uh) > 2 else np.zeros_like(uh)
    w = min(5, len(kappa))
    kappa = np.convolve(np.pad(kappa, (w // 2, w - 1 - w // 2), mode="edge"), np.ones(w) / w, mode="valid")
    limits = np.array([rmap.lanes[i].speed_limit or np.nan for i in lane_ids], dtype=np.float64)[lane_index]
    return LanePath(pts, heading, kappa, limits, list(lane_ids), lane_index)


def chain_path(rmap: RoadMap, chain: list[str]) -> LanePath:
    """The path along the centerlines of a chain of connected lanes."""
    parts = [rmap.lanes[i].centerline for i in chain]
    pts, idx = _resample_with_lanes(parts, list(range(len(chain))))
    return _finish(rmap, pts, chain, idx)


_PATHS: "weakref.WeakKeyDictionary[RoadMap, dict[tuple[str, ...], LanePath]]" = weakref.WeakKeyDictionary()
_PATHS_PER_MAP = 4096  # distinct chains kept per map (a few MB); the cache starts over when full


def cached_chain_path(rmap: RoadMap, chain: list[str]) -> LanePath:
    """:func:`chain_path`, kept per map and chain (generated scenes draw the same chains again and
    again). The arrays of the returned path are read-only: it is shared, so a caller copies to change it."""
    paths = _PATHS.get(rmap)
    if paths is None:
        paths = _PATHS[rmap] = {}
    key = tuple(chain)
    path = paths.get(key)
    if path is None:
        if len(paths) >= _PATHS_PER_MAP:
            paths.clear()
        path = chain_path(rmap, chain)
        for a in (path.points, path.heading, path.curvature, path.speed_limit, path.lane_index):
            a.setflags(write=False)
        path.lane_ids = tuple(path.lane_ids)
        paths[key] = path
    return path


def locate_on_line(line: np.ndarray, q: np.ndarray, tree=None) -> np.ndarray:
    """``shapely.line_locate_point(LineString(line), points(q))`` with GEOS's own arithmetic
    (LengthIndexOfPoint: the first segment of least ``pointToSegment`` distance, its start measure plus
    the clamped projection), bit for bit, but only over the segments that can be nearest: those with an
    end within (distance to the nearest vertex's segment + longest segment) of the point."""
    q = np.asarray(q, dtype=np.float64).reshape(-1, 2)
    out = np.zeros(len(q))
    if len(q) == 0:
        return out
    A, B = line[:-1], line[1:]
    ex, ey = B[:, 0] - A[:, 0], B[:, 1] - A[:, 1]
    len2 = ex * ex + ey * ey
    gx, gy = A[:, 0] - B[:, 0], A[:, 1] - B[:, 1]
    seglen = np.sqrt(gx * gx + gy * gy)
    start = np.concatenate([[0.0], np.cumsum(seglen)[:-1]])
    S = len(A)
    if tree is None:
        from scipy.spatial import cKDTree

        tree = cKDTree(line)
    _, v = tree.query(q, k=1)
    j0 = np.minimum(v, S - 1)
    d_up = _segment_distance(q, A[j0], B[j0], ex[j0], ey[j0], len2[j0])
    ball = tree.query_ball_point(q, d_up + seglen.max() + 1e-6)
    cnt = np.array([len(b) for b in ball])
    qi = np.repeat(np.arange(len(q)), cnt)
    vj = np.concatenate([np.asarray(b, dtype=np.int64) for b in ball])
    qi = np.concatenate([qi, qi]); seg = np.concatenate([vj - 1, vj])
    keep = (seg >= 0) & (seg < S)
    key = np.unique(qi[keep] * S + seg[keep])  # sorted by point, then segment index
    qi, seg = key // S, key % S
    d = _segment_distance(q[qi], A[seg], B[seg], ex[seg], ey[seg], len2[seg])
    order = np.lexsort((seg, d, qi))
    qo = qi[order]
    first = order[np.r_[True, qo[1:] != qo[:-1]]]
    p, i = q[qi[first]], seg[first]
    # segmentNearestMeasure: the projection factor, clamped to the segment
    same0 = (p[:, 0] == A[i, 0]) & (p[:, 1] == A[i, 1])
    same1 = (p[:, 0] == B[i, 0]) & (p[:, 1] == B[i, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        r = ((p[:, 0] - A[i, 0]) * ex[i] + (p[:, 1] - A[i, 1]) * ey[i]) / len2[i]
    r = np.where(same0, 0.0, np.where(same1, 1.0, r))
    meas = np.where(r <= 0.0, start[i], np.where(r <= 1.0, start[i] + r * seglen[i], start[i] + seglen[i]))
    out[qi[first]] = meas
    return out


def _segment_distance(p, A, B, ex, ey, len2):
    """GEOS ``Distance::pointToSegment``, elementwise."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r = ((p[:, 0] - A[:, 0]) * ex + (p[:, 1] - A[:, 1]) * ey) / len2
        s = ((A[:, 1] - p[:, 1]) * ex - (A[:, 0] - p[:, 0]) * ey) / len2
    dxa, dya = p[:, 0] - A[:, 0], p[:, 1] - A[:, 1]
    dxb, dyb = p[:, 0] - B[:, 0], p[:, 1] - B[:, 1]
    da, db = np.sqrt(dxa * dxa + dya * dya), np.sqrt(dxb * dxb + dyb * dyb)
    perp = np.abs(s) * np.sqrt(len2)
    same = (A[:, 0] == B[:, 0]) & (A[:, 1] == B[:, 1])
    return np.where(same | (r <= 0.0), da, np.where(r >= 1.0, db, perp))


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (10 - 15 * u + 6 * u * u)  # quintic: zero velocity and acceleration at both ends


def lane_change_path(rmap: RoadMap, chain_a: list[str], chain_b: list[str], s_start: float,
                     change_len: float) -> LanePath | None:
    """Drive ``chain_a`` up to ``s_start``, move across to ``chain_b`` over ``change_len`` metres
    (quintic blend of the two centerlines), then follow ``chain_b``. None if the two chains are not
    side by side over the change (centerlines more than 6 m apart) or too short."""
    pa = cached_chain_path(rmap, chain_a)
    pb = cached_chain_path(rmap, chain_b)
    ka0, ka1 = int(s_start / STEP_M), int((s_start + change_len) / STEP_M)
    if ka1 >= len(pa.points) - 1 or ka0 < 0:
        return None
    from scipy.spatial import cKDTree

    tree_b = cKDTree(pb.points)  # shared by both look-ups
    win = pa.points[ka0:ka1 + 1]
    sb = locate_on_line(pb.points, win, tree_b)
    if sb[-1] >= pb.length - 1.0 or np.any(np.diff(sb) <= 0):
        return None
    pb_win, _ = pb.at(sb)
    if np.max(np.linalg.norm(pb_win - win, axis=1)) > 6.0:
        return None
    w = _smoothstep(np.linspace(0.0, 1.0, len(win)))[:, None]
    blend = (1 - w) * win + w * pb_win
    kb1 = int(np.ceil(sb[-1] / STEP_M))
    pts_raw = np.vstack([pa.points[:ka0], blend, pb.points[kb1 + 1:]])
    cum = arc_lengths(pts_raw)
    n = max(int(np.floor(cum[-1] / STEP_M)) + 1, 2)
    s = np.arange(n) * STEP_M
    pts = np.column_stack([np.interp(s, cum, pts_raw[:, 0]), np.interp(s, cum, pts_raw[:, 1])])
    # lane of each sample: chain_a's before the middle of the change, chain_b's after it
    mid = s_start + change_len / 2.0
    on_a = s < mid
    ka = np.clip(np.floor(s / STEP_M).astype(int), 0, len(pa.lane_index) - 1)
    li = pa.lane_index[ka].copy()
    on_b = np.flatnonzero(~on_a)  # located on chain_b only where its lanes are used
    sb_all = locate_on_line(pb.points, pts[on_b], tree_b)
    kb = np.clip(np.floor(sb_all / STEP_M).astype(int), 0, len(pb.lane_index) - 1)
    li[on_b] = len(chain_a) + pb.lane_index[kb]
    return _finish(rmap, pts, list(chain_a) + list(chain_b), li)


def maneuver_candidates(rmap: RoadMap) -> dict[str, list]:
    """Lanes (or lane pairs) where each maneuver can start.

    ``left_turn``/``right_turn``: lanes turning by more than :data:`TURN_DEG`; ``straight``: all other
    drivable lanes; ``lane_change_left``/``_right``: ``(lane, neighbour)`` pairs of same-direction lanes
    at least 40 m long whose shared line may be crossed (not solid); ``merge``: lanes into a successor
    with several predecessors, and ``(lane, neighbour)`` pairs where the lane ends beside a neighbour.
    """
    out: dict[str, list] = {k: [] for k in ("straight", "left_turn", "right_turn", "lane_change_left",
                                             "lane_change_right", "merge")}
    thr = np.radians(TURN_DEG)
    for lid, lane in rmap.lanes.items():
        if not lane.drivable:
            continue
        turn = lane_turn(rmap, lid)
        if turn > thr:
            out["left_turn"].append(lid)
        elif turn < -thr:
            out["right_turn"].append(lid)
        else:
            out["straight"].append(lid)
        for side, nb, same, bound in (("left", lane.left_neighbor, lane.left_same_direction, lane.left),
                                      ("right", lane.right_neighbor, lane.right_same_direction, lane.right)):
            if nb is None or not same or not rmap.lanes[nb].drivable or lane.in_intersection:
                continue
            if bound.line_type.value in ("solid", "curb", "road_border"):
                continue
            if lane.length >= 40.0 and rmap.lanes[nb].length >= 40.0:
                out[f"lane_change_{side}"].append((lid, nb))
            if not _drivable(rmap, lane.successors) and _drivable(rmap, rmap.lanes[nb].successors):
                out["merge"].append((lid, nb))
        for succ in _drivable(rmap, lane.successors):
            if len(_drivable(rmap, rmap.lanes[succ].predecessors)) >= 2 and not rmap.lanes[succ].in_intersection:
                out["merge"].append(lid)
    return out
