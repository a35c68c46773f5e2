"""Intersections for Lanelet2 maps, which have no junction element.

A junction is where driving paths *cross*: two drivable lanelets whose centerlines intersect at a
point more than ``end_tolerance`` metres from every end of both centerlines conflict (merges and
splits, whose paths only touch at their shared end or start, do not). The connected components of
the "conflicts with" graph are the intersections; their members are all lanes (both directions of
bidirectional lanelets) of the component's lanelets. The incoming arms are the predecessors of
member lanes that are not members themselves, grouped by same-direction lateral adjacency (lanes
side by side on one approach form one arm). The intersection polygon is the union of its lanes
(left for :class:`RoadMap` to fill in).
"""

from __future__ import annotations

import numpy as np
import shapely

from geovla_core.maps import Intersection

__all__ = ["find_intersections"]


def _crossing(a, b, ends: np.ndarray, tol: float) -> bool:
    inter = shapely.intersection(a, b)
    if inter.is_empty:
        return False
    pts = shapely.get_coordinates(inter)
    if len(pts) == 0:
        return False
    d = np.linalg.norm(pts[:, None, :] - ends[None, :, :], axis=2).min(axis=1)
    return bool((d > tol).any())


def find_intersections(records: list[dict], end_tolerance: float = 1.0) -> list[Intersection]:
    """Intersections from lane records (dicts with ``id``, ``centerline``, ``drivable``, links)."""
    lanelet_of = {r["id"]: r["id"].split(":")[0] for r in records}
    lanelets: dict[str, np.ndarray] = {}
    for r in records:
        if r["drivable"]:
            lanelets.setdefault(lanelet_of[r["id"]], r["centerline"])
    ids = list(lanelets)
    if len(ids) < 2:
        return []
    lines = np.array([shapely.LineString(lanelets[i]) for i in ids], dtype=object)
    left, right = shapely.STRtree(lines).query(lines, predicate="intersects")
    rows, cols = [], []
    for i, j in zip(left, right):
        if i >= j:
            continue
        ends = np.array([lanelets[ids[i]][0], lanelets[ids[i]][-1], lanelets[ids[j]][0], lanelets[ids[j]][-1]])
        if _crossing(lines[i], lines[j], ends, end_tolerance):
            rows.append(i)
            cols.append(j)
    if not rows:
        return []
    parent = list(range(len(ids)))  # union-find over the conflict pairs

    def root(k: int) -> int:
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    for i, j in zip(rows, cols):
        parent[root(i)] = root(j)
    groups: dict[int, set[str]] = {}
    for k in set(rows) | set(cols):
        groups.setdefault(root(k), set()).add(ids[k])
    by_id = {r["id"]: r for r in records}
    out = []
    for members in sorted(groups.values(), key=lambda g: min(g)):
        lane_ids = sorted(r["id"] for r in records if r["drivable"] and lanelet_of[r["id"]] in members)
        member_set = set(lane_ids)
        incoming = sorted({p for lid in lane_ids for p in by_id[lid].get("predecessors", []) if p not in member_set})
        out.append(Intersection(f"junction-{min(members)}", tuple(lane_ids), None, _arms(incoming, by_id),
                                attributes={"lanelets": tuple(sorted(members))}))  # fmt: skip
    return out


def _arms(incoming: list[str], by_id: dict[str, dict]) -> tuple[tuple[str, ...], ...]:
    """Group incoming lanes into approach arms by same-direction lateral adjacency."""
    pool = set(incoming)
    arms = []
    while pool:
        start = min(pool)
        stack, arm = [start], set()
        while stack:
            lid = stack.pop()
            if lid in arm:
                continue
            arm.add(lid)
            rec = by_id[lid]
            for side in ("left", "right"):
                nb = rec.get(f"{side}_neighbor")
                if nb in pool and rec.get(f"{side}_same_direction", True):
                    stack.append(nb)
        pool -= arm
        arms.append(tuple(sorted(arm)))
    return tuple(arms)
