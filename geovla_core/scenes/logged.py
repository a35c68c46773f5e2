"""Logged scenes from recorded traffic (CommonRoad dynamic obstacles, via ``load_tracks``).

Every vehicle whose log covers 1.5 s of history and 4 s of future around a scene time becomes the
ego in turn (one scene every ``stride_s`` seconds of its log); every other obstacle becomes an agent.
Logs are resampled to 10 Hz by linear interpolation (heading on the unwrapped angle), e.g. DEU_A9's
0.2 s steps. The ego's logged box centre is converted to a Pacifica rear-axle pose
(:func:`~geovla_core.scenes.frames.center_to_rear_axle`); agents keep their box centres.

The route of a logged scene is the path the driver actually took (its logged rear-axle positions from
the oldest history pose to the end of its log) continued along the lane it ends in and that lane's
straightest successors, so that NAVSIM's 20 m look-ahead always finds a point.
"""

from __future__ import annotations

import math

import numpy as np

from geovla_core.maps import LoggedTrack, RoadMap
from geovla_core.types import EgoState, Trajectory

from .command import navsim_command
from .frames import center_to_rear_axle, rotate_vectors, world_to_ego_poses, wrap_angle
from .labels import classify_expert
from .scene import PAST_FRAMES, PAST_INTERVAL_S, TRACK_FRAMES, TRACK_INTERVAL_S, AgentTracks, MapRef, Route, Scene

__all__ = ["EGO_TYPES", "logged_scenes", "track_states", "ego_anchor_times"]

EGO_TYPES = ("car", "truck", "bus", "vehicle", "van", "motorcycle")
HISTORY_S = 1.5
FUTURE_S = 4.0
_EPS = 1e-6


def track_states(track: LoggedTrack, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Box-centre poses (T, 3) and world velocities (T, 2) at ``times`` (clamped to the log), and a
    validity mask (T,) of the times inside the log. Linear interpolation; heading unwrapped first."""
    t = np.asarray(times, dtype=np.float64)
    valid = (t >= track.t_start - _EPS) & (t <= track.t_end + _EPS)
    tc = np.clip(t, track.t_start, track.t_end)
    if len(track.times) == 1:
        poses = np.tile([track.xy[0, 0], track.xy[0, 1], track.heading[0]], (len(t), 1))
        return poses, np.tile(track.vel[0], (len(t), 1)), valid
    x = np.interp(tc, track.times, track.xy[:, 0])
    y = np.interp(tc, track.times, track.xy[:, 1])
    h = wrap_angle(np.interp(tc, track.times, np.unwrap(track.heading)))
    vel = track.vel
    vx, vy = np.interp(tc, track.times, vel[:, 0]), np.interp(tc, track.times, vel[:, 1])
    return np.column_stack([x, y, h]), np.column_stack([vx, vy]), valid


def ego_anchor_times(track: LoggedTrack, stride_s: float) -> np.ndarray:
    """Scene times (on the 10 Hz grid) with 1.5 s of log before and 4 s after."""
    lo = math.ceil((track.t_start + HISTORY_S) / TRACK_INTERVAL_S - 1e-6) * TRACK_INTERVAL_S
    hi = track.t_end - FUTURE_S
    if hi < lo - _EPS:
        return np.zeros(0)
    return np.round(np.arange(lo, hi + _EPS, stride_s), 6)


def _route(rmap: RoadMap, track: LoggedTrack, t0: float) -> Route | None:
    times = np.arange(t0 - HISTORY_S, track.t_end + _EPS, TRACK_INTERVAL_S)
    poses, _, _ = track_states(track, times)
    rear = center_to_rear_axle(poses)
    pi, li = rmap.lanes_at_points(rear[:, :2])
    lane_ids: list[str] = []
    for p, l in sorted(zip(pi.tolist(), li.tolist())):
        lid = rmap.lane_ids[l]
        lane = rmap.lanes[lid]
        if not lane.drivable:
            continue
        s = float(lane.project(rear[p, :2]))
        if abs(float(wrap_angle(lane.heading_at(s) - rear[p, 2]))) > math.radians(60):
            continue
        if not lane_ids or lane_ids[-1] != lid:
            if lid not in lane_ids:
                lane_ids.append(lid)
    pts = [rear[:, :2]]
    if lane_ids:  # continue along the last lane and its straightest successors for 60 m
        lane = rmap.lanes[lane_ids[-1]]
        s_end = float(lane.project(rear[-1, :2]))
        ext = [lane.point_at(np.linspace(s_end, lane.length, max(2, int((lane.length - s_end) // 2) + 2)))]
        total, cur, seen = lane.length - s_end, lane, set(lane_ids)
        while total < 60.0:
            succ = [s for s in cur.successors if rmap.lanes[s].drivable and s not in seen]
            if not succ:
                break
            h_end = cur.heading_at(cur.length)
            cur = min((rmap.lanes[s] for s in succ),
                      key=lambda ln: abs(float(wrap_angle(ln.heading_at(ln.length) - h_end))))
            seen.add(cur.id)
            lane_ids.append(cur.id)
            ext.append(cur.centerline)
            total += cur.length
        pts += ext
    line = np.concatenate(pts)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(line, axis=0), axis=1) > 0.05])
    line = line[keep]
    return Route(lane_ids, line) if len(line) >= 2 else None


def _tracks(others: list[LoggedTrack], times: np.ndarray, interval: float) -> AgentTracks:
    """The obstacles observed at some of ``times`` (one frame each), as :class:`AgentTracks`."""
    ids, types, sizes, poses, vels, valid = [], [], [], [], [], []
    for o in others:
        p, v, ok = track_states(o, times)
        if not ok.any():
            continue
        ids.append(o.id)
        types.append(o.obstacle_type)
        sizes.append((o.length, o.width))
        poses.append(p)
        vels.append(v)
        valid.append(ok)
    n, t = len(ids), len(times)
    return AgentTracks(ids, types, np.array(sizes).reshape(n, 2),
                       np.stack(poses, 1) if n else np.zeros((t, 0, 3)),
                       np.stack(vels, 1) if n else np.zeros((t, 0, 2)),
                       np.stack(valid, 1) if n else np.zeros((t, 0), bool), interval)


def _scene(rmap: RoadMap, map_ref: MapRef, ego: LoggedTrack, others: list[LoggedTrack], t0: float,
           token: str) -> Scene:
    h_times = t0 + np.array([-1.5, -1.0, -0.5, 0.0])
    f_times = t0 + np.arange(1, 9) * 0.5
    hist_c, _, _ = track_states(ego, h_times)
    fut_c, _, _ = track_states(ego, f_times)
    pose0 = center_to_rear_axle(hist_c[-1])
    hist = world_to_ego_poses(center_to_rear_axle(hist_c), pose0)
    fut = world_to_ego_poses(center_to_rear_axle(fut_c), pose0)
    # ego velocity / acceleration of the rear axle by central differences at 10 Hz, in the ego frame
    dt = TRACK_INTERVAL_S
    around, _, _ = track_states(ego, t0 + np.array([-2 * dt, -dt, 0.0, dt, 2 * dt]))
    r = center_to_rear_axle(around)[:, :2]
    vel = (r[2:] - r[:-2]) / (2 * dt)  # at t0-dt, t0, t0+dt
    acc = (vel[2] - vel[0]) / (2 * dt)
    v_ego = rotate_vectors(vel[1], -pose0[2])
    a_ego = rotate_vectors(acc, -pose0[2])

    tracks = _tracks(others, t0 + np.arange(TRACK_FRAMES) * TRACK_INTERVAL_S, TRACK_INTERVAL_S)
    past = _tracks(others, t0 - np.arange(PAST_FRAMES) * PAST_INTERVAL_S, PAST_INTERVAL_S)  # backwards from now
    route = _route(rmap, ego, t0)
    command = navsim_command(None if route is None else route.centerline, pose0)
    return Scene(
        token=token, kind="logged", map_ref=map_ref, ego_pose=pose0, history=hist,
        ego_state=EgoState(tuple(v_ego), tuple(a_ego)), command=command, expert=Trajectory(fut),
        agents=tracks, route=route, scenario=classify_expert(fut, float(np.hypot(*v_ego))),
        meta={"ego_track": ego.id, "t0": float(t0), "log_dt": ego.dt}, past_agents=past,
    )


def logged_scenes(rmap: RoadMap, map_ref: MapRef, tracks: list[LoggedTrack], stride_s: float = 0.5,
                  token_prefix: str | None = None) -> list[Scene]:
    """All logged scenes of a map: each vehicle with enough log becomes the ego at every ``stride_s``."""
    prefix = token_prefix or f"{rmap.name}-log"
    out = []
    for ego in tracks:
        if ego.obstacle_type not in EGO_TYPES:
            continue
        others = [o for o in tracks if o is not ego]
        for t0 in ego_anchor_times(ego, stride_s):
            out.append(_scene(rmap, map_ref, ego, others, float(t0), f"{prefix}-{ego.id}-{int(round(t0 * 10)):04d}"))
    return out
