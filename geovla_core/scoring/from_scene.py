"""Planning scenes (:class:`geovla_core.scenes.scene.Scene`, on real road maps) -> scoring scenes.

The road map becomes NAVSIM's layers: each drivable lane is a LANE (LANE_CONNECTOR inside an
intersection); the lanes of one road (``lane.road_id``) are unioned into a ROADBLOCK, intersections give
INTERSECTION polygons (the union of their lanes where the map has no polygon), parking areas CARPARK_AREA.
Intersection lanes that belong to no intersection are added as ROADBLOCKs, so they stay drivable. Only map
elements meeting the 200 m square around the ego centre are kept, as NAVSIM's map query does. Agents keep
their box-centre states at 10 Hz; their types map to NAVSIM's (car/truck/bus/... -> vehicle).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from ..types import Trajectory
from .constants import MAP_RADIUS, NUM_OBSERVATION_FRAMES, REAR_AXLE_TO_CENTER
from .errors import SceneFormatError
from .scene import EgoInit, MapPolygon, ScoringScene, Track

_VEHICLE = {"car", "truck", "bus", "vehicle", "van", "motorcycle", "motorbike", "priorityvehicle",
            "parkedvehicle", "train", "taxi", "trailer", "tram"}
_TYPE_MAP = {"pedestrian": "pedestrian", "bicycle": "bicycle", "cyclist": "bicycle", "bike": "bicycle",
             "traffic_cone": "traffic_cone", "cone": "traffic_cone", "barrier": "barrier",
             "roadboundary": "barrier", "median_strip": "barrier", "medianstrip": "barrier", "pillar": "barrier",
             "constructionzone": "czone_sign", "czone_sign": "czone_sign"}


def navsim_type(kind: str) -> str:
    """NAVSIM's object type for a source type word (unknown words become ``generic_object``)."""
    k = kind.lower().replace(" ", "").replace("-", "")
    if k in _VEHICLE:
        return "vehicle"
    return _TYPE_MAP.get(k, "generic_object")


def _parts(geom) -> list:
    return [g for g in getattr(geom, "geoms", [geom]) if g.geom_type == "Polygon" and not g.is_empty]


def _polys(pid: str, layer: str, geom) -> list[MapPolygon]:
    return [MapPolygon(pid, layer, np.asarray(p.exterior.coords)[:-1],
                       tuple(np.asarray(r.coords)[:-1] for r in p.interiors)) for p in _parts(geom)]


_MAP_LAYERS: dict[int, tuple[Any, list[MapPolygon], shapely.STRtree]] = {}


def map_layers(roadmap) -> tuple[list[MapPolygon], shapely.STRtree]:
    """All NAVSIM-layer polygons of a RoadMap and an STRtree over them (cached per map object)."""
    key = id(roadmap)
    if key in _MAP_LAYERS and _MAP_LAYERS[key][0] is roadmap:
        return _MAP_LAYERS[key][1], _MAP_LAYERS[key][2]
    out: list[MapPolygon] = []
    in_inter: set[str] = set()
    for inter in roadmap.intersections.values():
        members = [roadmap.lanes[i] for i in inter.lane_ids if roadmap.lanes[i].drivable]
        geom = inter.polygon if inter.polygon is not None else shapely.union_all([m.polygon for m in members])
        out += _polys(inter.id, "INTERSECTION", geom)
        in_inter.update(m.id for m in members)
    roads: dict[str, list] = {}
    for lane in roadmap.lanes.values():
        if not lane.drivable:
            continue
        out += _polys(lane.id, "LANE_CONNECTOR" if lane.in_intersection else "LANE", lane.polygon)
        if lane.in_intersection and lane.id in in_inter:
            continue
        roads.setdefault(lane.road_id or f"lane:{lane.id}", []).append(lane.polygon)
    for road_id, geoms in roads.items():
        out += _polys(f"roadblock:{road_id}", "ROADBLOCK", shapely.union_all(geoms))
    for area in roadmap.areas.values():
        if "parking" in area.area_type.lower() or "carpark" in area.area_type.lower():
            out += _polys(area.id, "CARPARK_AREA", area.polygon)
    tree = shapely.STRtree([shapely.Polygon(p.exterior, p.interiors or None) for p in out])
    _MAP_LAYERS[key] = (roadmap, out, tree)  # holding the map keeps its id from being reused
    return out, tree


def _centerline(xy: np.ndarray) -> np.ndarray:
    """``[x, y, heading]`` rows: each vertex's heading towards the next, the last repeating the one before, as
    nuPlan's ``discrete_path`` of each lane. Where lanes join, a route repeats the joint vertex; that
    zero-length step keeps the heading of the step before it (the end of the previous lane), not
    ``arctan2(0, 0) = 0``."""
    d = np.diff(xy, axis=0)
    heading = np.arctan2(d[:, 1], d[:, 0])
    step = np.flatnonzero((d != 0).any(axis=1))
    if len(step) and len(step) < len(d):  # carry the last real step's heading over repeated vertices
        last = np.maximum.accumulate(np.where((d != 0).any(axis=1), np.arange(len(d)), -1))
        heading = heading[np.where(last >= 0, last, step[0])]
    return np.column_stack([xy, np.append(heading, heading[-1])])


def scoring_scene(scene, roadmap=None) -> ScoringScene:
    """Convert one planning scene (its map is loaded through ``scene.load_map()`` unless given)."""
    where = f"scene {scene.token}"
    if scene.route is None:
        raise SceneFormatError(f"{where}: no route (the scorer needs the route lanes and centreline)")
    agents = scene.agents
    if agents.num_frames != NUM_OBSERVATION_FRAMES or abs(agents.interval_s - 0.1) > 1e-9:
        raise SceneFormatError(f"{where}: agents need {NUM_OBSERVATION_FRAMES} frames at 0.1 s, got "
                               f"{agents.num_frames} at {agents.interval_s} s")
    roadmap = roadmap if roadmap is not None else scene.load_map()
    x, y, h = (float(v) for v in scene.ego_pose)
    cx, cy = x + REAR_AXLE_TO_CENTER * np.cos(h), y + REAR_AXLE_TO_CENTER * np.sin(h)
    polys, tree = map_layers(roadmap)
    near = tree.query(shapely.box(cx - MAP_RADIUS, cy - MAP_RADIUS, cx + MAP_RADIUS, cy + MAP_RADIUS),
                      predicate="intersects")
    tracks = []
    for n, token in enumerate(agents.ids):
        states = np.concatenate([agents.poses[:, n], agents.velocity[:, n]], axis=-1)
        states[~agents.valid[:, n]] = np.nan
        if not agents.valid[:, n].any():
            continue
        length, width = (float(v) for v in agents.sizes[n])
        tracks.append(Track(token, navsim_type(agents.types[n]), length, width, 1.5, states))
    if "speed_limit_mps" in scene.meta:  # a scene source that knows the reference planner's limit (NAVSIM)
        speed = scene.meta["speed_limit_mps"]
    else:
        speed = next((roadmap.lanes[i].speed_limit for i in scene.route.lane_ids
                      if i in roadmap.lanes and roadmap.lanes[i].speed_limit), None)
    (vx, vy), (ax, ay) = scene.ego_state.velocity, scene.ego_state.acceleration
    return ScoringScene(
        token=scene.token,
        polygons=tuple(polys[i] for i in sorted(near)),
        route_lane_ids=scene.route.lane_ids,
        centerline=_centerline(scene.route.centerline),
        ego=EgoInit(x, y, h, vx, vy, ax, ay, int(scene.meta.get("time_us", 0))),
        tracks=tuple(tracks),
        expert_trajectory=np.asarray(scene.expert.poses, dtype=np.float64),
        expert_interval_s=float(scene.expert.interval_s),
        speed_limit_mps=float(speed) if speed else None,
        meta={"kind": scene.kind, "scenario": scene.scenario, "map": scene.map_ref.name},
    )


def scoring_scenes_from_dataset(root: str | Path) -> list[ScoringScene]:
    """Every scene of a scene dataset directory, converted (images are not read)."""
    from ..scenes.dataset import SceneDataset

    ds = SceneDataset(root, load_images=False)
    return [scoring_scene(ds.scene(i, load_image=False)) for i in range(len(ds))]


def human_predictions(scenes: Iterable[ScoringScene] | Mapping[str, ScoringScene]) -> dict[str, Any]:
    """The logged expert ("human agent") trajectory of every scene that has one, keyed by token."""
    items = scenes.values() if isinstance(scenes, Mapping) else scenes
    return {s.token: Trajectory(s.expert_trajectory, s.expert_interval_s) for s in items
            if s.expert_trajectory is not None}
