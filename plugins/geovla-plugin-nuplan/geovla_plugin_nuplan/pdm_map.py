"""The map side of NAVSIM v1.1's PDM-Closed at its first iteration, on a nuPlan map (:class:`.map_api.MapAPI`).

What ``PDMClosedPlanner.initialize`` + ``compute_planner_trajectory`` derive from the map before planning,
and what NAVSIM's metric cache stores of it:

1. route: the log's ``roadblock_ids`` (duplicates dropped), corrected at the ego's rear axle
   (``route_roadblock_correction``: a start off the route is linked by a backward, else forward, roadblock
   BFS; gaps between consecutive roadblocks are filled by a forward BFS; the route is cut where a roadblock
   connector overlaps an earlier one by more than 1 m^2); the route lanes are the corrected roadblocks'
   interior lanes / lane connectors, in order;
2. drivable map (``PDMDrivableMap.from_simulation``): roadblocks, their lanes, the lane connectors of
   roadblock connectors, intersections and car parks meeting the 200 m square around the ego centre;
3. starting lane (``_get_starting_lane``): among on-route lanes whose polygon meets the rear axle, the one
   whose nearest baseline vertex has the smallest heading error; else the first on-route lane holding the
   ego centre, else the nearest to the ego box; its speed limit is PDM-Closed's;
4. centreline (``_get_discrete_centerline``): a Dijkstra search over the route lanes from the starting lane
   to the last of the next 30 route roadblocks (cost: baseline length), the found lanes' baseline vertices
   concatenated.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import shapely

from geovla_core.errors import MapError

from .ego_pose import EGO_HALF_LENGTH, EGO_HALF_WIDTH, box_center
from .map_api import CARPARK_AREA, INTERSECTION, LANE, LANE_CONNECTOR, ROADBLOCK, ROADBLOCK_CONNECTOR, Block, LaneEdge, MapAPI



def _normalize(a):
    return np.arctan2(np.sin(a), np.cos(a))


@dataclass
class PDMClosedMap:
    """PDM-Closed's map-derived inputs (the metric cache's drivable map, route lanes and centreline)."""

    route_roadblock_ids: list[str]
    route_lane_ids: list[str]
    route_lanes: list[LaneEdge]
    drivable_tokens: list[str]
    drivable_layers: list[str]
    drivable_polygons: list
    starting_lane: LaneEdge
    centerline: np.ndarray  # (n, 3)

    @property
    def speed_limit_mps(self) -> float | None:
        return self.starting_lane.speed_limit_mps


# ---- 1. route -------------------------------------------------------------------------------------


def route_dicts(api: MapAPI, roadblock_ids: list[str], where: str = "route") -> tuple[dict[str, Block], dict[str, LaneEdge]]:
    """``_load_route_dicts``: roadblocks (or connectors) of the route and their interior lanes, in order."""
    blocks: dict[str, Block] = {}
    lanes: dict[str, LaneEdge] = {}
    for rid in dict.fromkeys(str(r) for r in roadblock_ids):
        block = api.block(rid)
        if block is None:
            raise MapError(f"{where}: roadblock {rid!r} is neither a roadblock nor a roadblock connector of {api.path}")
        blocks[block.id] = block
        for lane in block.interior_edges:
            lanes[lane.id] = lane
    return blocks, lanes


def _bfs(api: MapAPI, start_id: str, targets: list[str], max_depth: int, forward: bool):
    """``BreadthFirstSearchRoadBlock.search``: ``((path, path_ids), found)``."""
    start = api.block(start_id)
    queue: deque = deque([start, None])
    parent: dict[str, Block | None] = {f"{start.id}_1": None}
    end, end_depth, depth, found = start, 1, 1, False
    while queue:
        current = queue.popleft()
        if depth > max_depth:
            break
        if current is None:
            depth += 1
            queue.append(None)
            if queue[0] is None:
                break
            continue
        if current.id in targets and depth <= max_depth:
            end, end_depth, found = current, depth, True
            break
        for nxt in (current.outgoing_edges if forward else current.incoming_edges):
            queue.append(nxt)
            parent[f"{nxt.id}_{depth + 1}"] = current
            end, end_depth = nxt, depth + 1
    path, d = [end], end_depth
    while parent[f"{path[-1].id}_{d}"] is not None:
        path.append(parent[f"{path[-1].id}_{d}"])
        d -= 1
    if forward:
        path.reverse()
    return (path, [b.id for b in path]), found


def _roadblock_candidates(api: MapAPI, pose: np.ndarray, route: dict[str, Block],
                          heading_thresh: float = np.pi / 4, displacement_thresh: float = 3.0):
    """``get_current_roadblock_candidates`` at the rear-axle ``pose``."""
    xy = pose[:2]
    cands = api.proximal(xy, 1.0, ROADBLOCK) + api.proximal(xy, 1.0, ROADBLOCK_CONNECTOR)
    if not cands:
        for layer in (ROADBLOCK, ROADBLOCK_CONNECTOR):
            obj, _ = api.nearest(xy, layer)
            if obj is not None:
                cands.append(obj)
    if not cands:
        raise MapError(f"{api.path}: no roadblock near the ego at {xy.tolist()}")
    on_route, on_err, other, other_err, block_err = [], [], [], [], []
    for block in cands:
        best_disp = np.inf
        for lane in block.interior_edges:
            path = lane.discrete_path
            dists = ((path[:, :2] - xy[None]) ** 2.0).sum(axis=-1) ** 0.5
            i = int(np.argmin(dists))
            heading_err = np.abs(_normalize(path[i, 2] - pose[2]))
            disp = dists[i]
            best_disp = min(best_disp, disp)
            if heading_err < heading_thresh and disp < displacement_thresh:
                (on_route if block.id in route else other).append(block)
                (on_err if block.id in route else other_err).append(disp)
        block_err.append(best_disp)
    if on_route:
        return on_route[int(np.argmin(on_err))], on_route
    if other:
        return other[int(np.argmin(other_err))], other
    return cands[int(np.argmin(block_err))], cands


def _remove_loops(blocks: list[Block], ids: list[str]) -> tuple[list[Block], list[str]]:
    seen: list = []
    loop = None
    for idx, block in enumerate(blocks):
        if block.layer != ROADBLOCK_CONNECTOR:
            continue
        if not seen:
            seen.append(block.polygon)
            continue
        box = shapely.box(*block.polygon.bounds)
        for geom in seen:
            if shapely.intersects(shapely.box(*geom.bounds), box) and geom.intersection(block.polygon).area > 1:
                loop = idx
                break
        if loop:
            break
        seen.append(block.polygon)
    if loop:
        return blocks[:loop], ids[:loop]
    return blocks, ids


def corrected_route(api: MapAPI, pose: np.ndarray, route: dict[str, Block],
                    depth_backward: int = 15, depth_forward: int = 30) -> list[str]:
    """``route_roadblock_correction`` at the rear-axle ``pose`` (x, y, heading)."""
    start, start_cands = _roadblock_candidates(api, pose, route)
    start_ids = [b.id for b in start_cands]
    blocks, ids = list(route.values()), list(route.keys())
    if start.id not in ids:  # fix 1: the ego starts off the route
        (path, path_ids), found = _bfs(api, ids[0], start_ids, depth_backward, forward=False)
        if found:
            blocks[:0], ids[:0] = path[:-1], path_ids[:-1]
        else:
            (path, path_ids), found = _bfs(api, start.id, ids[:3], depth_forward, forward=True)
            if found:
                end = int(np.argmax(np.array(ids) == path_ids[-1]))
                blocks, ids = blocks[end + 1:], ids[end + 1:]
                blocks[:0], ids[:0] = path, path_ids
    to_insert = {}
    for i in range(len(blocks) - 1):  # fix 2: link consecutive roadblocks
        if ids[i] in [b.id for b in blocks[i + 1].incoming_edges]:
            continue
        (path, path_ids), found = _bfs(api, ids[i], [ids[i + 1]], depth_forward, forward=True)
        if found and path and len(path) >= 3:
            to_insert[i] = (path[1:-1], path_ids[1:-1])
    offset = 1
    for i, (path, path_ids) in to_insert.items():
        blocks[i + offset:i + offset] = path
        ids[i + offset:i + offset] = path_ids
        offset += len(path)
    blocks, ids = _remove_loops(blocks, ids)  # fix 3
    return ids


# ---- 2. drivable map ------------------------------------------------------------------------------


def drivable_map(api: MapAPI, center_xy: np.ndarray, radius: float = 100.0) -> tuple[list[str], list[str], list]:
    """``PDMDrivableMap.from_simulation``: (tokens, layers, polygons) in NAVSIM's order."""
    near = {layer: api.proximal(center_xy, radius, layer)
            for layer in (ROADBLOCK, ROADBLOCK_CONNECTOR, INTERSECTION, CARPARK_AREA)}
    tokens, layers, polys = [], [], []

    def add(objs, layer):
        for o in objs:
            tokens.append(o.id)
            layers.append(layer)
            polys.append(o.polygon)

    add(near[ROADBLOCK], ROADBLOCK)
    for layer, lane_layer in ((ROADBLOCK, LANE), (ROADBLOCK_CONNECTOR, LANE_CONNECTOR)):
        for block in near[layer]:
            add(block.interior_edges, lane_layer)
    add(near[INTERSECTION], INTERSECTION)
    add(near[CARPARK_AREA], CARPARK_AREA)
    return tokens, layers, polys


# ---- 3. starting lane -----------------------------------------------------------------------------


def ego_box(pose: np.ndarray) -> shapely.Polygon:
    """The ego's footprint polygon (FL, RL, RR, FR) from its rear-axle pose."""
    h = pose[2]
    c = box_center(pose)
    fwd, left = np.array([np.cos(h), np.sin(h)]), np.array([np.cos(h + np.pi / 2), np.sin(h + np.pi / 2)])
    pts = [c + EGO_HALF_LENGTH * fwd + EGO_HALF_WIDTH * left, c - EGO_HALF_LENGTH * fwd + EGO_HALF_WIDTH * left,
           c - EGO_HALF_LENGTH * fwd - EGO_HALF_WIDTH * left, c + EGO_HALF_LENGTH * fwd - EGO_HALF_WIDTH * left]
    return shapely.Polygon(pts)


def starting_lane(pose: np.ndarray, center_xy: np.ndarray, drivable: tuple[list[str], list[str], list],
                  route_lanes: dict[str, LaneEdge]) -> LaneEdge:
    """``_get_starting_lane`` for the rear-axle ``pose``."""
    tokens, _, polys = drivable
    point = shapely.Point(float(pose[0]), float(pose[1]))
    hits = [tokens[i] for i in np.flatnonzero(shapely.intersects(np.array(polys, dtype=object), point))] if polys else []
    lanes, errors = [], []
    for token in hits:
        if token in route_lanes:
            lane = route_lanes[token]
            path = lane.discrete_path
            d = ((pose[None, :2] - path[:, :2]) ** 2).sum(axis=-1) ** 0.5
            lanes.append(lane)
            errors.append(np.abs(_normalize(path[int(np.argmin(d)), 2] - pose[2])))
    if lanes:
        return lanes[int(np.argmin(np.abs(errors)))]
    best, best_d = None, np.inf
    center = shapely.Point(float(center_xy[0]), float(center_xy[1]))
    footprint = ego_box(pose)
    for lane in route_lanes.values():
        if lane.polygon.contains(center):
            return lane
        d = lane.polygon.distance(footprint)
        if d < best_d:
            best, best_d = lane, d
    if best is None:
        raise MapError("the route has no lanes: cannot find PDM-Closed's starting lane")
    return best


# ---- 4. centreline --------------------------------------------------------------------------------


def _dijkstra(start: LaneEdge, candidates: list[str], target: Block) -> list[LaneEdge]:
    queue, frontier, dist, depth = [start], [start.id], [1], [1]
    parent: dict[str, LaneEdge | None] = {start.id: None}
    expanded, expanded_id, expanded_dist, expanded_depth = [], [], [], []
    end, found = start, False
    while queue:
        d, idx = min((val, i) for i, val in enumerate(dist))
        current, current_depth = queue[idx], depth[idx]
        del dist[idx], queue[idx], frontier[idx], depth[idx]
        if current.get_roadblock_id() == target.id:
            end, found = current, True
            break
        expanded.append(current)
        expanded_id.append(current.id)
        expanded_dist.append(d)
        expanded_depth.append(current_depth)
        for nxt in current.outgoing_edges:
            if nxt.id not in candidates:
                continue
            alt = d + nxt.length
            if nxt.id not in expanded_id and nxt.id not in frontier:
                parent[nxt.id] = current
                queue.append(nxt)
                frontier.append(nxt.id)
                dist.append(alt)
                depth.append(current_depth + 1)
                end = nxt
            elif nxt.id in frontier:
                j = frontier.index(nxt.id)
                if alt < dist[j]:
                    parent[nxt.id] = current
                    dist[j] = alt
                    depth[j] = current_depth + 1
    if not found:
        deepest = max(expanded_depth)
        at = [i for i, v in enumerate(expanded_depth) if v == deepest]
        _, k = min((expanded_dist[i], j) for j, i in enumerate(at))
        end = expanded[at[k]]
    path = [end]
    while parent[path[-1].id] is not None:
        path.append(parent[path[-1].id])
    return path[::-1]


def centerline(blocks: dict[str, Block], lanes: dict[str, LaneEdge], start: LaneEdge, search_depth: int = 30) -> np.ndarray:
    """``_get_discrete_centerline``: ``(n, 3)`` x, y, heading."""
    ids = list(blocks)
    start_idx = int(np.argmax(np.array(ids) == start.get_roadblock_id()))
    window = list(blocks.values())[start_idx:start_idx + search_depth]
    plan = _dijkstra(start, list(lanes), window[-1])
    return np.concatenate([lane.discrete_path for lane in plan])


# ---- all together ---------------------------------------------------------------------------------


def pdm_closed_map(api: MapAPI, rear_axle_pose: np.ndarray, center_xy: np.ndarray, roadblock_ids: list[str],
                   radius: float = 100.0, where: str = "route") -> PDMClosedMap:
    """Everything PDM-Closed takes from the map for an ego at ``rear_axle_pose`` (x, y, heading; the centre
    ``center_xy`` as NAVSIM's EgoState holds it) with the log's route ``roadblock_ids``."""
    pose = np.asarray(rear_axle_pose, dtype=np.float64)
    center_xy = np.asarray(center_xy, dtype=np.float64)
    if not list(roadblock_ids):
        raise MapError(f"{where}: empty roadblock_ids (NAVSIM scenes need a route)")
    blocks, _ = route_dicts(api, roadblock_ids, where)
    blocks, lanes = route_dicts(api, corrected_route(api, pose, blocks), where)
    drivable = drivable_map(api, center_xy, radius)
    lane = starting_lane(pose, center_xy, drivable, lanes)
    return PDMClosedMap(list(blocks), list(lanes), list(lanes.values()), *drivable, starting_lane=lane,
                        centerline=centerline(blocks, lanes, lane))
