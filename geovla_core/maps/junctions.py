"""Junctions, merges/splits and allowed manoeuvres ahead of a lane position.

A junction is an :class:`~geovla_core.maps.model.Intersection` of the map or, for lanes flagged
``in_intersection`` that belong to none, a connected group of such lanes (id ``"auto:<lane>"``).
Its *arms* are the roads that meet there: the lanes entering (predecessors of member lanes) and
leaving it (successors) are grouped when they share a ``road_id``, belong to the same CommonRoad
``incoming``, or point the same way out of the junction (within 35 degrees) and lie within 40 m
of each other; the number of groups is the number of arms.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from geovla_core.maps.geometry import wrap_angle
from geovla_core.maps.model import LineType

if TYPE_CHECKING:
    from geovla_core.maps.roadmap import RoadMap

__all__ = [
    "JunctionInfo",
    "LaneEvent",
    "Manoeuvres",
    "allowed_manoeuvres",
    "count_arms",
    "junction_kind",
    "junction_members",
    "junction_of",
    "merges_and_splits_ahead",
    "next_intersection",
    "turn_of",
]

ARM_ANGLE = np.deg2rad(35.0)
ARM_DISTANCE = 40.0
STRAIGHT_TURN = np.deg2rad(30.0)
U_TURN = np.deg2rad(150.0)

_CACHE: weakref.WeakKeyDictionary[RoadMap, dict] = weakref.WeakKeyDictionary()


def _junctions(rmap: RoadMap) -> dict:
    cache = _CACHE.setdefault(rmap, {})
    if "of" not in cache:
        of: dict[str, str] = {}
        members: dict[str, list[str]] = {}
        for iid, inter in rmap.intersections.items():
            for lid in inter.lane_ids:
                of.setdefault(lid, iid)
                members.setdefault(iid, []).append(lid)
        for lid, lane in rmap.lanes.items():  # flagged lanes outside any Intersection: flood-fill
            if not lane.in_intersection or lid in of:
                continue
            key, stack = f"auto:{lid}", [lid]
            of[lid] = key
            members[key] = []
            while stack:
                cur = stack.pop()
                members[key].append(cur)
                c = rmap.lanes[cur]
                for nb in c.successors + c.predecessors:
                    if nb not in of and rmap.lanes[nb].in_intersection:
                        of[nb] = key
                        stack.append(nb)
        cache["of"], cache["members"], cache["arms"] = of, members, {}
    return cache


def junction_of(rmap: RoadMap, lane_id: str) -> str | None:
    """Id of the junction the lane belongs to, or None."""
    return _junctions(rmap)["of"].get(lane_id)


def junction_members(rmap: RoadMap, junction_id: str) -> list[str]:
    return list(_junctions(rmap)["members"].get(junction_id, []))


def _heading(points: np.ndarray, at_end: bool) -> float:
    d = points[-1] - points[-2] if at_end else points[1] - points[0]
    return float(np.arctan2(d[1], d[0]))


class _UnionFind:
    """Union-find whose sets carry labels (the incoming group a lane belongs to): two sets with
    different labels are never joined, since the map itself says they are different arms."""

    def __init__(self) -> None:
        self.parent: dict[str, str] = {}
        self.label: dict[str, int | None] = {}

    def add(self, a: str, label: int | None = None) -> None:
        if a not in self.parent:
            self.parent[a] = a
            self.label[a] = label

    def find(self, a: str) -> str:
        while self.parent[a] != a:
            self.parent[a] = self.parent[self.parent[a]]
            a = self.parent[a]
        return a

    def union(self, a: str, b: str) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return
        la, lb = self.label[ra], self.label[rb]
        if la is not None and lb is not None and la != lb:
            return
        root, child = min(ra, rb), max(ra, rb)
        self.parent[child] = root
        self.label[root] = la if la is not None else lb


def _close(a: tuple[np.ndarray, float], b: tuple[np.ndarray, float]) -> bool:
    return abs(float(wrap_angle(a[1] - b[1]))) < ARM_ANGLE and float(np.linalg.norm(a[0] - b[0])) < ARM_DISTANCE


def count_arms(rmap: RoadMap, junction_id: str) -> int:
    """Number of roads meeting at the junction (see the module docstring for the grouping).

    Entering lanes (and the map's incoming groups, which are never merged with each other) define
    arms first. Each leaving lane is then
    followed along its straightest successors (up to 6 lanes, since some maps split the crossing into
    several lanes) until one lies on the road of a known arm; a leaving lane that never does is
    grouped by direction and distance, and forms a new (exit-only) arm if it matches nothing.
    """
    cache = _junctions(rmap)
    if junction_id in cache["arms"]:
        return cache["arms"][junction_id]
    from geovla_core.maps.routing import straightest_successor

    members = set(cache["members"].get(junction_id, []))
    inter = rmap.intersections.get(junction_id)
    incoming = inter.incoming if inter is not None else ()
    geo: dict[str, tuple[np.ndarray, float]] = {}  # lane -> (point at the junction, outward direction)
    for lid in sorted({p for m in members for p in rmap.lanes[m].predecessors if p not in members}
                      | {p for arm in incoming for p in arm}):
        c = rmap.lanes[lid].centerline
        geo[lid] = (c[-1], _heading(c, True) + np.pi)
    uf = _UnionFind()
    group = {p: g for g, arm in enumerate(incoming) for p in arm}
    for lid in geo:
        uf.add(lid, group.get(lid))
    for arm in incoming:
        for p in arm[1:]:
            uf.union(arm[0], p)
    ids = sorted(geo)
    for i, a in enumerate(ids):
        ra = rmap.lanes[a].road_id
        for b in ids[i + 1:]:
            if (ra is not None and ra == rmap.lanes[b].road_id) or _close(geo[a], geo[b]):
                uf.union(a, b)
    arm_roads: dict[str, set[str]] = {}
    for lid in ids:
        rid = rmap.lanes[lid].road_id
        if rid is not None:
            arm_roads.setdefault(uf.find(lid), set()).add(rid)
    known_roads = set().union(*arm_roads.values()) if arm_roads else set()
    for q in sorted({x for m in members for x in rmap.lanes[m].successors if x not in members}):
        walk, cur = [q], q
        while len(walk) < 6:
            nxt = straightest_successor(rmap, cur)
            if nxt is None or nxt in walk or nxt in members:
                break
            walk.append(nxt)
            cur = nxt
        if any(rmap.lanes[w].road_id in known_roads for w in walk if rmap.lanes[w].road_id is not None):
            continue
        c = rmap.lanes[q].centerline
        here = (c[0], _heading(c, False))
        key = f"exit:{q}"
        uf.add(key)
        geo[key] = here
        for other in list(geo):
            if other != key and _close(here, geo[other]):
                uf.union(key, other)
    n = len({uf.find(i) for i in geo})
    cache["arms"][junction_id] = n
    return n


def junction_kind(arms: int) -> str:
    return {3: "three-way", 4: "four-way"}.get(arms, "other")


@dataclass(frozen=True)
class JunctionInfo:
    """The next junction along the lane graph: ``distance`` from the ego to where the path enters it
    (0 when the ego is already inside), its kind and arm count, and the path's first lane in it."""

    junction_id: str
    kind: str
    arms: int
    distance: float
    entry_lane: str
    inside: bool


def next_intersection(rmap: RoadMap, lane_id: str, s: float, max_distance: float = 200.0, *,
                      prefer: Sequence[str] | None = None) -> JunctionInfo | None:
    """The first junction on the path ahead (straightest successors unless ``prefer``), or None."""
    from geovla_core.maps.routing import path_ahead

    route = path_ahead(rmap, lane_id, s, max_distance, prefer=prefer)
    for k, lid in enumerate(route.lane_ids):
        jid = junction_of(rmap, lid)
        if jid is not None:
            dist = 0.0 if k == 0 else float(route.lane_starts[k])
            if dist > max_distance:
                return None
            arms = count_arms(rmap, jid)
            return JunctionInfo(jid, junction_kind(arms), arms, dist, lid, k == 0)
    return None


@dataclass(frozen=True)
class LaneEvent:
    """A split (lane with several successors: ``distance`` to its end) or merge (lane with several
    predecessors: ``distance`` to its start) on the path ahead."""

    kind: str  # "split" | "merge"
    distance: float
    lane_id: str
    other_lane_ids: tuple[str, ...]
    in_intersection: bool


def merges_and_splits_ahead(rmap: RoadMap, lane_id: str, s: float, distance: float = 200.0, *,
                            prefer: Sequence[str] | None = None, include_junctions: bool = False) -> list[LaneEvent]:
    """Splits and merges within ``distance`` m along the path ahead, nearest first. Those that only
    fan lanes out into or gather them out of a junction are left out unless ``include_junctions``."""
    from geovla_core.maps.routing import path_ahead

    route = path_ahead(rmap, lane_id, s, distance, prefer=prefer)
    of = _junctions(rmap)["of"]
    events: list[LaneEvent] = []
    starts = list(route.lane_starts) + [route.length]
    for k, lid in enumerate(route.lane_ids):
        lane = rmap.lanes[lid]
        full_end = float(starts[k]) + lane.length - (route.start_s if k == 0 else 0.0)
        if len(lane.successors) > 1 and full_end <= distance + 1e-9:
            junc = any(x in of for x in lane.successors)
            if include_junctions or not junc:
                nxt = route.lane_ids[k + 1] if k + 1 < len(route.lane_ids) else None
                others = tuple(x for x in lane.successors if x != nxt)
                events.append(LaneEvent("split", full_end, lid, others, junc))
        if k > 0 and len(lane.predecessors) > 1:
            junc = any(x in of for x in lane.predecessors)
            if include_junctions or not junc:
                prev = route.lane_ids[k - 1]
                others = tuple(x for x in lane.predecessors if x != prev)
                events.append(LaneEvent("merge", float(starts[k]), lid, others, junc))
    return sorted(events, key=lambda e: e.distance)


def turn_of(rmap: RoadMap, lane_id: str) -> str:
    """``"straight"``, ``"left"``, ``"right"`` or ``"u_turn"`` for a lane entering a junction, from the
    heading change through its chain of junction lanes (the map's own ``attributes["turn"]`` wins)."""
    lane = rmap.lanes[lane_id]
    if lane.attributes.get("turn") in ("straight", "left", "right", "u_turn"):
        return lane.attributes["turn"]
    from geovla_core.maps.routing import straightest_successor

    jid = junction_of(rmap, lane_id)
    chain, cur = [lane_id], lane_id
    while True:
        nxt = straightest_successor(rmap, cur)
        if nxt is None or nxt in chain or (jid is not None and junction_of(rmap, nxt) != jid):
            break
        chain.append(nxt)
        cur = nxt
    h0 = _heading(rmap.lanes[chain[0]].centerline, False)
    total = 0.0  # sum the turning lane by lane so turns beyond 180 degrees are not folded
    prev = h0
    for lid in chain:
        c = rmap.lanes[lid].centerline
        d = np.diff(c, axis=0)
        h = np.unwrap(np.concatenate([[prev], np.arctan2(d[:, 1], d[:, 0])]))
        total += float(h[-1] - h[0])
        prev = float(h[-1])
    if abs(total) >= U_TURN:
        return "u_turn"
    if abs(total) < STRAIGHT_TURN:
        return "straight"
    return "left" if total > 0 else "right"


@dataclass(frozen=True)
class Manoeuvres:
    """What the ego may do from its lane: lane changes now, and the turns offered at the next
    junction reachable without changing lanes (``junction_lanes`` maps each turn to the lanes)."""

    lane_change_left: bool
    lane_change_right: bool
    straight: bool
    left_turn: bool
    right_turn: bool
    u_turn: bool
    junction_id: str | None = None
    junction_distance: float | None = None
    junction_lanes: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def names(self) -> list[str]:
        return [n for n in ("straight", "left_turn", "right_turn", "u_turn", "lane_change_left", "lane_change_right")
                if getattr(self, n)]


def _can_change(rmap: RoadMap, lane_id: str, side: str, unknown_ok: bool) -> bool:
    lane = rmap.lanes[lane_id]
    nb = lane.left_neighbor if side == "left" else lane.right_neighbor
    same = lane.left_same_direction if side == "left" else lane.right_same_direction
    line = (lane.left if side == "left" else lane.right).line_type
    if nb is None or not same or not rmap.lanes[nb].drivable or lane.in_intersection:
        return False
    return line.crossable or (unknown_ok and line is LineType.UNKNOWN)


def allowed_manoeuvres(rmap: RoadMap, lane_id: str, s: float, lookahead: float = 150.0, *,
                       unknown_line_crossable: bool = True) -> Manoeuvres:
    """Lane changes allowed by the neighbour links and the line between (dashed or virtual; unknown
    too when ``unknown_line_crossable``, since many maps leave markings out), and the turns at the
    nearest junction reachable along successors within ``lookahead`` m."""
    lane = rmap.lane(lane_id)
    of = _junctions(rmap)["of"]
    found: list[tuple[float, str, str]] = []  # (distance, junction, entry lane)
    if lane_id in of:
        found = [(0.0, of[lane_id], lane_id)]
    else:
        frontier = [(lane.length - s, lane_id)]
        seen = {lane_id}
        while frontier:
            dist, cur = frontier.pop()
            for nxt in rmap.lanes[cur].successors:
                if nxt in seen or not rmap.lanes[nxt].drivable:
                    continue
                seen.add(nxt)
                if nxt in of:
                    found.append((dist, of[nxt], nxt))
                elif dist + rmap.lanes[nxt].length < lookahead:
                    frontier.append((dist + rmap.lanes[nxt].length, nxt))
    turns: dict[str, list[str]] = {}
    jid = jdist = None
    if found:
        jdist, jid, _ = min(found)
        for d, j, entry in found:
            if j == jid:
                turns.setdefault(turn_of(rmap, entry), []).append(entry)
    straight = "straight" in turns if jid is not None else (bool(lane.successors) or s < lane.length)
    return Manoeuvres(
        lane_change_left=_can_change(rmap, lane_id, "left", unknown_line_crossable),
        lane_change_right=_can_change(rmap, lane_id, "right", unknown_line_crossable),
        straight=straight,
        left_turn="left" in turns,
        right_turn="right" in turns,
        u_turn="u_turn" in turns,
        junction_id=jid,
        junction_distance=jdist,
        junction_lanes={k: tuple(v) for k, v in turns.items()},
    )
