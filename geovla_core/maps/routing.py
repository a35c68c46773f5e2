"""Following and searching the lane graph: the path ahead of a lane position, routes between lanes.

A :class:`Route` is a sequence of lane ids joined by successor links (and, when a search allows it,
lane changes to a same-direction neighbour) with its centerline as one polyline.
"""

from __future__ import annotations

import itertools
import weakref
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from geovla_core.maps.errors import MapError
from geovla_core.maps.geometry import (
    arc_lengths,
    concat_polylines,
    substring,
    wrap_angle,
)

if TYPE_CHECKING:
    from geovla_core.maps.roadmap import RoadMap

LANE_CHANGE_LENGTH = 10.0
"""Metres a route's centerline takes to move over to the neighbouring lane."""

__all__ = ["LANE_CHANGE_LENGTH", "Route", "path_ahead", "route_from", "shortest_route", "straightest_successor"]


@dataclass
class Route:
    """Lanes in driving order, from arc length ``start_s`` on the first lane to ``end_s`` on the last
    (None: its end).

    ``transitions[i]`` says how ``lane_ids[i + 1]`` is reached: ``"successor"``, ``"lane_change_left"``
    or ``"lane_change_right"``. ``lane_starts[i]`` is the distance along the route where lane ``i``
    begins (0 for the first); :attr:`centerline` (built on first use) is the route as one polyline.
    """

    lane_ids: list[str]
    lane_starts: np.ndarray
    length: float
    start_s: float = 0.0
    end_s: float | None = None
    transitions: list[str] = field(default_factory=list)
    _line: np.ndarray | None = field(default=None, repr=False)
    _rmap: RoadMap | None = field(default=None, repr=False)

    @property
    def centerline(self) -> np.ndarray:
        if self._line is None:
            self._line = _build(self._rmap, self.lane_ids, self.start_s, self.end_s, self.transitions).centerline
        return self._line

    def lane_at(self, s: float) -> str:
        """Id of the lane the route is on at distance ``s`` along it."""
        i = int(np.searchsorted(self.lane_starts, s, side="right")) - 1
        return self.lane_ids[max(i, 0)]


def _successor_route(rmap: RoadMap, ids: list[str], start_s: float, end_s: float | None) -> Route:
    """A successor-only route; its distances follow from the lane lengths, the polyline is lazy."""
    lengths = np.array([rmap.lanes[i].length for i in ids])
    lengths[0] -= start_s
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    total = float(lengths.sum() - (0.0 if end_s is None else rmap.lanes[ids[-1]].length - end_s))
    return Route(list(ids), starts, max(total, 0.0), float(start_s), end_s, ["successor"] * (len(ids) - 1), None, rmap)


def _end_heading(points: np.ndarray) -> float:
    d = points[-1] - points[-2]
    return float(np.arctan2(d[1], d[0]))


def _start_heading(points: np.ndarray) -> float:
    d = points[1] - points[0]
    return float(np.arctan2(d[1], d[0]))


_STRAIGHTEST: weakref.WeakKeyDictionary[RoadMap, dict[str, str | None]] = weakref.WeakKeyDictionary()


def straightest_successor(rmap: RoadMap, lane_id: str) -> str | None:
    """The successor whose overall heading (start to end) turns least from this lane's end heading;
    None at a dead end. Ties break on the lower id so the choice is deterministic."""
    cache = _STRAIGHTEST.setdefault(rmap, {})
    if lane_id in cache:
        return cache[lane_id]
    lane = rmap.lane(lane_id)
    if not lane.successors:
        cache[lane_id] = None
        return None
    h0 = _end_heading(lane.centerline)

    def turn(sid: str) -> tuple[float, str]:
        c = rmap.lanes[sid].centerline
        chord = c[-1] - c[0]
        h = np.arctan2(chord[1], chord[0]) if np.hypot(*chord) > 1e-6 else _start_heading(c)
        return abs(float(wrap_angle(h - h0))), sid

    cache[lane_id] = min(lane.successors, key=turn)
    return cache[lane_id]


def _build(rmap: RoadMap, lane_ids: list[str], start_s: float, end_s: float | None, transitions: list[str]) -> Route:
    """Join the lanes' centerlines. A lane change leaves the old lane halfway along what is left of
    it and joins the new lane ``LANE_CHANGE_LENGTH`` m ahead of the point beside it (one diagonal
    segment)."""
    parts, starts, acc = [], [], 0.0
    for k, lid in enumerate(lane_ids):
        lane = rmap.lanes[lid]
        s0 = start_s if k == 0 else 0.0
        if k > 0 and transitions[k - 1] != "successor":
            s0 = min(float(lane.project(parts[-1][-1])) + LANE_CHANGE_LENGTH, lane.length)
        if k == len(lane_ids) - 1:
            s1 = lane.length if end_s is None else end_s
        elif transitions[k] != "successor":
            s1 = 0.5 * (s0 + lane.length)
        else:
            s1 = lane.length
        if s1 - s0 <= 1e-9:
            piece = lane.point_at(np.array([min(s0, lane.length)] * 2))
        else:
            piece = substring(lane.centerline, s0, s1, lane.arc)
        if parts:
            acc += float(np.linalg.norm(piece[0] - parts[-1][-1]))  # the lane-change diagonal, if any
        starts.append(acc)
        acc += float(arc_lengths(piece)[-1])
        parts.append(piece)
    line = concat_polylines(parts)
    if len(line) < 2:
        line = np.vstack([line, line])
    return Route(list(lane_ids), np.asarray(starts), float(arc_lengths(line)[-1]), float(start_s), end_s,
                 list(transitions), line, rmap)


def path_ahead(
    rmap: RoadMap,
    lane_id: str,
    s: float,
    distance: float,
    *,
    prefer: Sequence[str] | None = None,
) -> Route:
    """Follow successors from arc length ``s`` on ``lane_id`` for up to ``distance`` metres.

    At a split the next lane is taken from ``prefer`` (e.g. a planned route) when one of the
    successors is in it, else the straightest successor. The route stops early at a dead end or
    when a lane would repeat (a loop).
    """
    lane = rmap.lane(lane_id)
    s = float(np.clip(s, 0.0, lane.length))
    ids, remaining = [lane.id], distance - (lane.length - s)
    preferred = set(prefer or ())
    while remaining > 0:
        cur = rmap.lanes[ids[-1]]
        nxt = next((x for x in cur.successors if x in preferred), None) or straightest_successor(rmap, cur.id)
        if nxt is None or nxt in ids:
            break
        ids.append(nxt)
        remaining -= rmap.lanes[nxt].length
    end_s = rmap.lanes[ids[-1]].length + remaining if remaining < 0 else None
    return _successor_route(rmap, ids, s, end_s)


def route_from(
    rmap: RoadMap,
    lane_id: str,
    distance: float,
    *,
    s: float = 0.0,
    turns: Sequence[str] = (),
) -> Route:
    """A route of about ``distance`` metres from ``lane_id``; at each split the successor is chosen by
    the next entry of ``turns`` (``"left"``, ``"right"``, ``"straight"``), then the straightest."""
    lane = rmap.lane(lane_id)
    ids, remaining, pending = [lane.id], distance - (lane.length - s), list(turns)
    while remaining > 0:
        cur = rmap.lanes[ids[-1]]
        if not cur.successors:
            break
        if len(cur.successors) > 1 and pending:
            nxt = _pick_turn(rmap, cur.id, pending.pop(0))
        else:
            nxt = straightest_successor(rmap, cur.id)
        if nxt is None or nxt in ids:
            break
        ids.append(nxt)
        remaining -= rmap.lanes[nxt].length
    end_s = rmap.lanes[ids[-1]].length + remaining if remaining < 0 else None
    return _successor_route(rmap, ids, s, end_s)


def _pick_turn(rmap: RoadMap, lane_id: str, turn: str) -> str:
    h0 = _end_heading(rmap.lanes[lane_id].centerline)
    turns = {}
    for sid in rmap.lanes[lane_id].successors:
        c = rmap.lanes[sid].centerline
        turns[sid] = float(wrap_angle(_end_heading(c) - h0))
    if turn == "left":
        return max(turns, key=lambda k: turns[k])
    if turn == "right":
        return min(turns, key=lambda k: turns[k])
    if turn == "straight":
        return min(turns, key=lambda k: abs(turns[k]))
    raise ValueError(f"turn must be left, right or straight, got {turn!r}")


# -- shortest paths ------------------------------------------------------------------------------
_GRAPHS: weakref.WeakKeyDictionary[RoadMap, dict[tuple[bool, float], tuple]] = weakref.WeakKeyDictionary()


def _graph(rmap: RoadMap, lane_changes: bool, change_cost: float):
    cache = _GRAPHS.setdefault(rmap, {})
    key = (lane_changes, change_cost)
    if key not in cache:
        index = {lid: i for i, lid in enumerate(rmap.lane_ids)}
        rows, cols, w, kind = [], [], [], {}
        for lid, lane in rmap.lanes.items():
            if not lane.drivable:
                continue
            i = index[lid]
            for sid in lane.successors:
                if rmap.lanes[sid].drivable:
                    rows.append(i), cols.append(index[sid]), w.append(max(lane.length, 1e-3))
                    kind[(i, index[sid])] = "successor"
            if lane_changes:
                for nb, same, name in ((lane.left_neighbor, lane.left_same_direction, "lane_change_left"),
                                       (lane.right_neighbor, lane.right_same_direction, "lane_change_right")):
                    if nb is not None and same and rmap.lanes[nb].drivable and (i, index[nb]) not in kind:
                        rows.append(i), cols.append(index[nb]), w.append(change_cost + 0.5 * lane.length)
                        kind[(i, index[nb])] = name
        n = len(rmap.lane_ids)
        from scipy.sparse import csr_matrix  # imported when a route is asked for (scipy.sparse costs ~0.3 s)

        cache[key] = (index, csr_matrix((w, (rows, cols)), shape=(n, n)), kind)
    return cache[key]


def shortest_route(
    rmap: RoadMap,
    start: str,
    goal: str,
    *,
    lane_changes: bool = True,
    lane_change_cost: float = 10.0,
) -> Route:
    """Shortest route from the start of lane ``start`` to the end of lane ``goal`` over successor
    links (cost: lane length) and, with ``lane_changes``, same-direction neighbours (cost: half the
    lane plus ``lane_change_cost`` metres). Raises :class:`MapError` when ``goal`` is unreachable."""
    rmap.lane(start), rmap.lane(goal)
    index, matrix, kind = _graph(rmap, lane_changes, float(lane_change_cost))
    i, j = index[start], index[goal]
    from scipy.sparse.csgraph import dijkstra

    _, pred = dijkstra(matrix, directed=True, indices=i, return_predecessors=True)
    if i != j and pred[j] < 0:
        raise MapError(f"{rmap.source_path or rmap.name}: lane {goal} is not reachable from lane {start}")
    chain = [j]
    while chain[-1] != i:
        chain.append(int(pred[chain[-1]]))
    chain.reverse()
    ids = [rmap.lane_ids[k] for k in chain]
    transitions = [kind[(a, b)] for a, b in itertools.pairwise(chain)]
    return _build(rmap, ids, 0.0, None, transitions)
