"""A PDM-Closed-like reference planner, for scenes that come without a reference trajectory.

Built like NAVSIM's metric-cache PDM-Closed: IDM policies at five fractions of the speed limit times three
paths (route centreline and +-1 m parallels) = 15 proposals, unrolled along their paths; each is simulated
with the LQR + bicycle model and scored by the PDM scorer itself, and the best proposal's unrolled states
become the reference trajectory. PDM-Closed quirks kept: the leading agent is searched every second step
(at step 1 the all-zero initial lead forces one braking step), objects count when they touch the driving
corridor ahead, leading-agent distance is the polygon distance from the ego box.

Differences from PDM-Closed: it scores against the logged future (PDM-Closed forecasts the current
detections at constant velocity), it follows the scene's centreline instead of a lane-graph search, and
red lights are not modelled (v1.1 scoring ignores them too).
"""

from __future__ import annotations

import numpy as np
import shapely
import shapely.ops

from . import constants as C
from .constants import ReferencePlannerConfig
from .ego_box import ego_coords, polygons
from .simulation import normalize_angle
from .trajectory import HEADING, STATE_SIZE, X, Y


class _Path:
    """A discrete path with arc-length interpolation (``PDMPath``)."""

    def __init__(self, poses: np.ndarray):
        self.poses = poses.copy()
        self.poses[:, 2] = np.unwrap(self.poses[:, 2])
        self.progress = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1))])
        self.length = float(self.progress[-1])
        self.line = shapely.LineString(poses[:, :2])

    def interpolate(self, distances: np.ndarray) -> np.ndarray:
        d = np.clip(distances, 1e-5, self.length)
        out = np.stack([np.interp(d, self.progress, self.poses[:, k]) for k in range(3)], axis=-1)
        out[..., 2] = normalize_angle(out[..., 2])
        return out

    def project(self, xy: np.ndarray) -> np.ndarray:
        return shapely.line_locate_point(self.line, shapely.points(xy))

    def substring(self, start: float, end: float) -> shapely.LineString:
        return shapely.ops.substring(self.line, max(0.0, start), min(self.length, end))


def _parallel(poses: np.ndarray, offset: float) -> np.ndarray:
    theta = poses[:, 2] + np.pi / 2
    return np.stack([poses[:, 0] + np.cos(theta) * offset, poses[:, 1] + np.sin(theta) * offset, poses[:, 2]], axis=1)


def unroll_proposals(prepared, config: ReferencePlannerConfig | None = None) -> np.ndarray:
    """``(L * S, 41, 11)`` IDM proposals (lateral path outer, speed fraction inner), world frame."""
    config = config or ReferencePlannerConfig()
    scene = prepared.scene
    init = prepared.initial_state
    obs = prepared.observation
    limit = scene.speed_limit_mps if scene.speed_limit_mps is not None else config.fallback_target_velocity
    targets = np.asarray(config.speed_limit_fractions) * limit
    n_lon = len(targets)
    dt, steps = C.DT, C.NUM_POSES
    horizon_steps = C.NUM_OBSERVATION_FRAMES - 1  # PDM-Closed's trajectory sampling: 50 poses
    out = []
    for offset in config.lateral_offsets:
        path = _Path(scene.centerline if offset == 0.0 else _parallel(scene.centerline, offset))
        progress0 = float(path.project(init[None, :2])[0])
        states = np.zeros((n_lon, steps + 1, STATE_SIZE))
        states[:, 0, :3] = path.interpolate(np.array([progress0]))[0]
        x = np.full(n_lon, progress0)
        v = np.full(n_lon, init[3])
        lead = np.zeros((n_lon, 3))  # progress, velocity, rear length (all zero before the first search)
        corridor = path.substring(progress0, progress0 + abs(targets.max()) * horizon_steps * dt).buffer(
            C.EGO_WIDTH / 2, cap_style="square")
        for t in range(1, steps + 1):
            if t % config.leading_agent_update_rate == 0:
                lead = _leading_agents(obs, t, corridor, path, x, states[:, t - 1], C.EGO_LENGTH / 2)
            s_star = (config.min_gap_to_lead_agent + v * config.headway_time
                      + (v * (v - lead[:, 1])) / (2 * np.sqrt(config.accel_max * config.decel_max)))
            s_alpha = np.maximum(lead[:, 0] - x - lead[:, 2], config.min_gap_to_lead_agent)
            with np.errstate(divide="ignore", invalid="ignore"):
                v_dot = config.accel_max * (1 - (v / targets) ** config.acceleration_exponent - (s_star / s_alpha) ** 2)
            v_dot = np.clip(np.nan_to_num(v_dot, nan=-config.decel_max), -config.decel_max, config.accel_max)
            x, v = x + dt * v, v + dt * v_dot
            states[:, t, :3] = path.interpolate(x)
        out.append(states)
    return np.concatenate(out)


def _leading_agents(obs, t: int, corridor, path: _Path, ego_progress: np.ndarray, ego_states: np.ndarray,
                    free_rear: float) -> np.ndarray:
    lead = np.zeros((len(ego_progress), 3))
    lead[:, 0] = path.length
    lead[:, 2] = free_rear
    entries = obs.frame_entries[:, t]
    entries = entries[entries >= 0]
    if len(entries):
        entries = entries[shapely.intersects(corridor, obs.entry_polygons[entries])]
    if len(entries) == 0:
        return lead
    obj_progress = path.project(obs.entry_centroids[entries])
    ego_polys = polygons(ego_coords(ego_states[None, :, :3]))[0]
    for i in range(len(ego_progress)):
        ahead = obj_progress > ego_progress[i]
        if not ahead.any():
            continue
        cand = entries[ahead]
        dist = shapely.distance(ego_polys[i], obs.entry_polygons[cand])
        j = int(np.argmin(dist))
        e = cand[j]
        track = obs.entry_track[e]
        lead[i] = (ego_progress[i] + dist[j], 0.0, 0.0)
        if obs.is_agent[track]:
            rel = normalize_angle(obs.first_heading[track] - ego_states[i, HEADING])
            lead[i, 1] = obs.first_speed[track] * np.cos(rel)
    return lead


def plan_reference(prepared, score_fn, config: ReferencePlannerConfig | None = None) -> np.ndarray:
    """The best of the 15 proposals as ``(41, 3)`` world-frame rear-axle poses.

    ``score_fn(proposal_states) -> scores`` scores the proposals together (the PDM scorer, injected to keep
    this module free of the aggregation code).
    """
    proposals = unroll_proposals(prepared, config or ReferencePlannerConfig())
    scores = score_fn(proposals)
    best = int(np.argmax(scores))
    return proposals[best][:, [X, Y, HEADING]]
