"""NAVSIM v1.1's metric cache built from raw OpenScene logs and a nuPlan map, without NAVSIM or nuPlan.

What ``run_metric_caching`` (``MetricCacheProcessor.compute_metric_cache``) stores for a scene, recomputed:

* the ego state at the current frame (``NavSimScenario.get_ego_state_at_iteration(0)``: rear-axle pose from
  ``ego2global_translation`` and the rotation's yaw, body-frame velocity and acceleration as float32);
* the observation: the log's 2 Hz boxes of frames 0..10 after the current one, moved to the world frame
  with each frame's ego pose (``annotations_to_detection_tracks``), interpolated per track to 51 frames at
  10 Hz (``_interpolate_gt_observation``; a track seen once stays at its one box in every frame);
* the red lights of the current frame on route lane connectors (``traffic_lights``), which PDM-Closed stops at;
* PDM-Closed's map inputs (:mod:`.pdm_map`: corrected route, route lanes, drivable map, centreline, speed
  limit) and its trajectory (the core's :func:`geovla_core.scoring.reference_planner.plan_reference`);
* for scoring NAVSIM's two reference agents: the logged expert's future (``Scene.get_future_trajectory``)
  and the constant-velocity agent's trajectory.

:meth:`RawMetricCache.to_scoring_scene` gives the core's ``ScoringScene``, which ``PDMScorer`` scores as
NAVSIM's ``run_pdm_score`` scores the cache.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from geovla_core.errors import DatasetError
from geovla_core.scoring import EgoInit, MapPolygon, ScoringScene, Track

from .ego_pose import box_center, rear_axle
from .map_api import MapAPI
from .openscene import quaternion_yaw, relative_poses
from .pdm_map import PDMClosedMap, pdm_closed_map

NUM_HISTORY_FRAMES, NUM_FUTURE_FRAMES = 4, 10
AGENT_TYPES = ("vehicle", "pedestrian", "bicycle")
OBJECT_TYPES = AGENT_TYPES + ("traffic_cone", "barrier", "czone_sign", "generic_object")
GT_STEP_S, TIME_HORIZON_S, INTERPOLATE_STEP_S = 0.5, 5.0, 0.1


def _normalize(a):
    return np.arctan2(np.sin(a), np.cos(a))


@dataclass
class _Frame:
    pose: np.ndarray  # rear axle x, y, heading as the log gives it
    velocity: np.ndarray  # float32 (2,) body frame
    acceleration: np.ndarray  # float32 (2,)
    timestamp: int
    token: str
    roadblock_ids: list[str]
    red_lights: list[str]  # lane connector ids whose traffic light is red
    objects: list[tuple[str, str, np.ndarray, float, float, float, np.ndarray]]  # token, type, (x,y,h), l, w, h, v


def _frame(d: dict[str, Any], where: str) -> _Frame:
    try:
        t = np.asarray(d["ego2global_translation"], dtype=np.float64).reshape(-1)
        pose = np.array([t[0], t[1], quaternion_yaw(d["ego2global_rotation"])], dtype=np.float64)
        dyn = d["ego_dynamic_state"]
        velocity = np.array(dyn[:2], dtype=np.float32)
        acceleration = np.array(dyn[2:], dtype=np.float32)
        anns = d["anns"]
        boxes, names = anns["gt_boxes"], anns["gt_names"]
        vel3, tracks = anns["gt_velocity_3d"], anns["track_tokens"]
        token, timestamp = str(d["token"]), int(d["timestamp"])
        roadblocks = [str(r) for r in d["roadblock_ids"]]
        red = [str(int(c)) if isinstance(c, (int, np.integer)) else str(c)
               for c, is_red in (d.get("traffic_lights") or []) if bool(is_red)]
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise DatasetError(f"{where}: malformed frame ({type(exc).__name__}: {exc})") from None
    if not (len(boxes) == len(names) == len(vel3) == len(tracks)):
        raise DatasetError(f"{where}: anns gt_boxes, gt_names, gt_velocity_3d and track_tokens differ in length")
    rear = rear_axle(pose)
    sin, cos = np.sin(rear[2]), np.cos(rear[2])
    objects = []
    for box, name, v, track in zip(boxes, names, vel3, tracks):
        if name not in OBJECT_TYPES:
            raise DatasetError(f"{where}: object {track!r} has type {name!r}, not one of {list(OBJECT_TYPES)}")
        x, y, h = box[0], box[1], box[6]
        xr, yr, hr = x * cos - y * sin, x * sin + y * cos, _normalize(h + rear[2])
        center = np.array([xr + rear[0], yr + rear[1], _normalize(hr)], dtype=np.float64)
        world_v = np.zeros(2)
        if name in AGENT_TYPES:
            world_v = np.array([v[0] * cos - v[1] * sin, v[0] * sin + v[1] * cos], dtype=np.float64)
        objects.append((str(track), str(name), center, float(box[3]), float(box[4]), float(box[5]), world_v))
    return _Frame(pose, velocity, acceleration, timestamp, token, roadblocks, red, objects)


def interpolate_observation(frames: list[_Frame]) -> tuple[Track, ...]:
    """``_interpolate_gt_observation``: the 11 frames at 2 Hz -> tracks of 51 box-centre states at 10 Hz."""
    from scipy.interpolate import interp1d

    rel_t = np.arange(0, (TIME_HORIZON_S * 1 / GT_STEP_S) + 1, 1, dtype=float) * GT_STEP_S
    rows: dict[str, list[np.ndarray]] = {}
    first: dict[str, tuple] = {}
    for t, frame in zip(rel_t, frames):
        for obj in frame.objects:
            token, kind, center, *_, v = obj
            state = np.zeros(6)
            state[:4] = (t, *center)
            if kind in AGENT_TYPES:
                state[4:] = v
            rows.setdefault(token, []).append(state)
            first.setdefault(token, obj)
    times = np.arange(0, int(TIME_HORIZON_S / INTERPOLATE_STEP_S) + 1, 1, dtype=float) * INTERPOLATE_STEP_S
    tracks = []
    for token, states_list in rows.items():
        arr = np.array(states_list, dtype=np.float64)
        _, kind, center, length, width, height, v = first[token]
        states = np.full((len(times), 5), np.nan)
        if arr[0, 0] == arr[-1, 0]:  # seen once: NAVSIM repeats the original object in every frame
            states[:] = (*center, *(v if kind in AGENT_TYPES else (0.0, 0.0)))
        else:
            values = arr[:, 1:].copy()
            values[:, 2] = np.unwrap(values[:, 2], axis=0)
            fn = interp1d(arr[:, 0], values, axis=0)
            for i, t in enumerate(times):
                if arr[0, 0] <= t <= arr[-1, 0]:
                    s = fn(t)
                    s[2] = _normalize(s[2])
                    states[i] = s
        tracks.append(Track(token, kind, length, width, height, states))
    return tuple(tracks)


def observation(frames: Sequence[dict[str, Any]], where: str = "log", first_index: int = 0) -> tuple[Track, ...]:
    """NAVSIM's 51-frame observation from frame dicts starting at the current frame (the current one and the 10
    after it are used): the tracks :func:`build_metric_cache` stores. ``first_index`` numbers the frames in errors."""
    n = int(TIME_HORIZON_S / GT_STEP_S) + 1
    return interpolate_observation([_frame(f, f"{where}, frame {first_index + i}") for i, f in enumerate(frames[:n])])


def _detections(frame: _Frame) -> tuple[Track, ...]:
    """The objects of the current frame, as PDM-Closed receives them (first state row only)."""
    out = []
    for token, kind, center, length, width, height, v in frame.objects:
        states = np.full((1, 5), np.nan)
        states[0] = (*center, *v)
        out.append(Track(token, kind, length, width, height, states))
    return tuple(out)


@dataclass
class RawMetricCache:
    """One scene's metric-cache contents rebuilt from raw files (world frame, rear axle, metres, seconds)."""

    token: str
    log_name: str
    ego: EgoInit
    ego_center: np.ndarray  # (x, y, heading) of the box centre, as nuPlan's EgoState stores it
    ego_velocity: np.ndarray  # float32 (2,), what NAVSIM agents read
    detections: tuple[Track, ...]  # the current frame's objects, what PDM-Closed forecasts
    red_light_ids: list[str]  # on-route lane connectors whose light is red in the current frame
    tracks: tuple[Track, ...]  # the 51-frame observation
    pdm_map: PDMClosedMap
    expert_poses: np.ndarray  # (8, 3) logged future in the ego rear-axle frame at 0.5 s
    trajectory: np.ndarray | None = None  # (51, 3) PDM-Closed rear-axle poses at t0 + k * 0.1 s

    @property
    def route_lane_ids(self) -> list[str]:
        return self.pdm_map.route_lane_ids

    @property
    def centerline(self) -> np.ndarray:
        return self.pdm_map.centerline

    def map_polygons(self) -> tuple[MapPolygon, ...]:
        out = []
        for token, layer, geom in zip(self.pdm_map.drivable_tokens, self.pdm_map.drivable_layers,
                                      self.pdm_map.drivable_polygons):
            for part in getattr(geom, "geoms", [geom]):
                out.append(MapPolygon(token, layer, np.asarray(part.exterior.coords)[:-1],
                                      tuple(np.asarray(r.coords)[:-1] for r in part.interiors)))
        return tuple(out)

    def to_scoring_scene(self) -> ScoringScene:
        """The core's scoring scene (the PDM-Closed reference planned first when not yet done)."""
        if self.trajectory is None:
            self.plan()
        return ScoringScene(
            token=self.token, polygons=self.map_polygons(), route_lane_ids=tuple(self.route_lane_ids),
            centerline=self.centerline, ego=self.ego, tracks=self.tracks, reference_trajectory=self.trajectory,
            expert_trajectory=self.expert_poses, expert_interval_s=GT_STEP_S,
            speed_limit_mps=self.pdm_map.speed_limit_mps,
            meta={"source": "navsim-raw", "log_name": self.log_name},
        )

    def plan(self) -> np.ndarray:
        """PDM-Closed's trajectory (the core's reference planner on this scene's inputs)."""
        from geovla_core.scoring.engine import PreparedScene
        from geovla_core.scoring.reference_planner import plan_reference

        scene = ScoringScene(token=self.token, polygons=self.map_polygons(), route_lane_ids=tuple(self.route_lane_ids),
                             centerline=self.centerline, ego=self.ego, tracks=self.tracks,
                             speed_limit_mps=self.pdm_map.speed_limit_mps)
        lanes = dict(zip(self.pdm_map.route_lane_ids, self.pdm_map.route_lanes))
        red = tuple(lanes[i].polygon for i in self.red_light_ids)
        self.trajectory = plan_reference(PreparedScene.build(scene), detections=self.detections, red_lights=red)
        return self.trajectory

    def constant_velocity_poses(self, num_poses: int = 8, dt: float = GT_STEP_S) -> np.ndarray:
        """NAVSIM's ``ConstantVelocityAgent``: straight ahead at the current speed, float32 like NAVSIM."""
        speed = float(np.float64((self.ego_velocity ** 2).sum(-1)) ** 0.5)  # numpy 1.x promotes the scalar
        return np.array([[float((i + 1) * dt) * speed, 0.0, 0.0] for i in range(num_poses)], dtype=np.float32)


def build_metric_cache(frames: Sequence[dict[str, Any]], api: MapAPI, where: str = "log",
                       num_trajectory_frames: int = 8) -> RawMetricCache:
    """The metric-cache contents of the NAVSIM scene made of ``frames`` (4 history + 10 future frame
    dicts of an OpenScene log; the current frame is the 4th)."""
    need = NUM_HISTORY_FRAMES + NUM_FUTURE_FRAMES
    if len(frames) < need:
        raise DatasetError(f"{where}: a NAVSIM scene needs {need} frames, got {len(frames)}")
    parsed = [_frame(f, f"{where}, frame {i}") for i, f in enumerate(frames[:need])]
    current = parsed[NUM_HISTORY_FRAMES - 1]
    pose = current.pose
    ego = EgoInit(x=float(pose[0]), y=float(pose[1]), heading=float(pose[2]),
                  vx=float(current.velocity[0]), vy=float(current.velocity[1]),
                  ax=float(current.acceleration[0]), ay=float(current.acceleration[1]), time_us=current.timestamp)
    center = box_center(pose)
    rear = rear_axle(pose)
    pdm = pdm_closed_map(api, rear, center, current.roadblock_ids, where=f"{where}, frame {NUM_HISTORY_FRAMES - 1}")
    future = parsed[NUM_HISTORY_FRAMES - 1:]
    observation = interpolate_observation(future[:int(TIME_HORIZON_S / GT_STEP_S) + 1])
    expert = relative_poses(pose, np.array([f.pose for f in future[1:num_trajectory_frames + 1]]))
    log_name = str(frames[NUM_HISTORY_FRAMES - 1].get("log_name", ""))
    red = [i for i in current.red_lights if i in pdm.route_lane_ids]  # NAVSIM keeps the on-route ones
    return RawMetricCache(current.token, log_name, ego, np.array([*center, pose[2]]), current.velocity,
                          _detections(current), red, observation, pdm, expert)


def log_scenes(log: str | Path) -> list[list[dict[str, Any]]]:
    """The NAVSIM scenes (14-frame windows) of one OpenScene log, read by :func:`.openscene.read_log`."""
    from .openscene import read_log, scene_windows

    return [w.frames for w in scene_windows(read_log(log), log)]
