"""Generated scenes on any RoadMap: a sampled route, IDM traffic, the ego's IDM drive as the expert.

Timeline (10 Hz): the simulation starts ``warmup_s`` before the oldest history pose; the scene time
``t = 0`` is ``warmup_s + 1.5 s`` in; the expert future is ``t = 0.5 .. 4 s`` and agents are recorded
for ``t = 0 .. 5 s`` (51 frames) and at the history times (``past_agents``). Everything is drawn from the ``numpy.random.Generator`` passed in,
so a scene is a pure function of (map, seed, index). :func:`generate_scenes` draws several scenes of a
map together (one simulation pass for all of them) and gives the same scenes as one call each.
"""

from __future__ import annotations

import bisect
import weakref
from dataclasses import dataclass, field

import numpy as np

from geovla_core.maps import RoadMap
from geovla_core.types import EgoState, Trajectory

from .command import navsim_command
from .frames import EGO_LENGTH, EGO_WIDTH, REAR_AXLE_TO_CENTER, world_to_ego_poses
from .idm import IDMParams, Rollout, Vehicle, simulate_many, speed_profile
from .labels import classify_expert
from .routing import (STEP_M, LanePath, cached_chain_path, lane_change_path, maneuver_candidates, random_chain_backward,
                      random_chain_forward)
from .scene import PAST_FRAMES, PAST_INTERVAL_S, TRACK_FRAMES, AgentTracks, MapRef, Route, Scene

__all__ = ["GeneratorConfig", "generate_scene", "generate_scenes", "draw_scene", "finish_scenes", "MANEUVERS"]

MANEUVERS = ("straight", "left_turn", "right_turn", "lane_change_left", "lane_change_right", "merge")
DT = 0.1
HISTORY_STEPS = 15  # 1.5 s: history poses at -1.5, -1.0, -0.5, 0 s
FUTURE_STEPS = 40  # 4 s
AGENT_TYPES = (("car", 4.6, 1.9, 0.82), ("truck", 9.0, 2.5, 0.08), ("bus", 12.0, 2.55, 0.04),
               ("motorcycle", 2.2, 0.8, 0.06))  # type, length, width, probability


@dataclass(frozen=True)
class GeneratorConfig:
    """Knobs of the scene generator (defaults give urban/highway-like traffic at legal speeds)."""

    default_speed_limit: float = 13.89  # m/s (50 km/h) where the map gives none
    warmup_s: float = 1.0
    min_agents: int = 2
    max_agents: int = 14
    standstill_prob: float = 0.06
    maneuver_weights: dict = field(default_factory=lambda: {
        "straight": 0.30, "left_turn": 0.22, "right_turn": 0.22, "lane_change_left": 0.09,
        "lane_change_right": 0.09, "merge": 0.08})
    idm: IDMParams = IDMParams()


def _choice_cdf(p: np.ndarray) -> list[float]:
    """The cumulative weights ``Generator.choice(len(p), p=p)`` draws from, by its own arithmetic."""
    cdf = np.asarray(p, dtype=np.float64).cumsum()
    cdf /= cdf[-1]
    return cdf.tolist()


def _choose(rng: np.random.Generator, cdf: list[float]) -> int:
    """``rng.choice(len(cdf), p=p)`` for ``cdf = _choice_cdf(p)``: the same single uniform draw and index
    (the first cumulative weight above it), without the call's argument checks."""
    return bisect.bisect_right(cdf, rng.random())


_TYPE_P = np.array([t[3] for t in AGENT_TYPES])
_TYPE_CDF = _choice_cdf(_TYPE_P / _TYPE_P.sum())
MIN_SPACING_M = 9.0  # between spawned vehicles' centres


def _too_close(centre: np.ndarray, taken: list[np.ndarray]) -> bool:
    """Whether ``centre`` is nearer than MIN_SPACING_M to any of ``taken``: ``np.linalg.norm`` per pair,
    which is asked only when the squared distances (computed at once) leave the answer in doubt."""
    d = np.asarray(taken) - centre
    m = float((d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]).min())
    if abs(m - MIN_SPACING_M ** 2) > 1e-6 * MIN_SPACING_M ** 2:  # far beyond any rounding of either sum
        return m < MIN_SPACING_M ** 2
    return min(float(np.linalg.norm(centre - t)) for t in taken) < MIN_SPACING_M


_CANDIDATES: "weakref.WeakKeyDictionary[RoadMap, dict]" = weakref.WeakKeyDictionary()


def _candidates(rmap: RoadMap) -> dict:
    c = _CANDIDATES.get(rmap)
    if c is None:
        c = _CANDIDATES[rmap] = maneuver_candidates(rmap)
    return c


def _length(rmap: RoadMap, chain: list[str]) -> float:
    return float(sum(rmap.lanes[i].length for i in chain))


def _ego_path(rmap: RoadMap, maneuver: str, rng: np.random.Generator, v_nom: float):
    """(path, s_event) for the maneuver, or None when this draw does not work out."""
    item = _candidates(rmap)[maneuver]
    pick = item[int(rng.integers(len(item)))]
    if isinstance(pick, tuple):  # lane change / merge out of an ending lane
        lane, nb = pick
        back = random_chain_backward(rmap, lane, 60.0, rng)
        chain_b = random_chain_forward(rmap, nb, 260.0, rng)
        s_lane = _length(rmap, back)
        lane_len = rmap.lanes[lane].length
        change = float(np.clip(v_nom * rng.uniform(3.5, 5.0), 20.0, max(20.0, lane_len - 4.0)))
        if change > lane_len - 2.0:
            return None
        if maneuver == "merge":
            s_start = s_lane + lane_len - change - rng.uniform(1.0, 3.0)
        else:
            s_start = s_lane + rng.uniform(0.0, max(0.0, lane_len - change - 2.0))
        path = lane_change_path(rmap, back + [lane], chain_b, max(s_start, 0.0), change)
        return (path, s_start) if path is not None else None
    back = random_chain_backward(rmap, pick, 60.0, rng)
    chain = random_chain_forward(rmap, pick, 260.0, rng, first=back + [pick])
    path = cached_chain_path(rmap, chain)
    s_key = _length(rmap, back)
    if maneuver == "straight":
        s_event = rng.uniform(s_key, s_key + rmap.lanes[pick].length)
    elif maneuver == "merge":
        s_event = s_key + rmap.lanes[pick].length
    else:
        s_event = s_key
    return path, s_event


def _spawn_agents(rmap: RoadMap, ego: Vehicle, n: int, cfg: GeneratorConfig, rng: np.random.Generator):
    taken = [ego.path.point_at(ego.s + REAR_AXLE_TO_CENTER)]
    agents: list[tuple[Vehicle, str]] = []
    region_pts = ego.path.points[int(ego.s // STEP_M): int(ego.s // STEP_M) + 140: 10]
    import shapely

    region = shapely.buffer(shapely.linestrings(region_pts), 35.0) if len(region_pts) >= 2 else \
        shapely.buffer(shapely.points(region_pts[0]), 50.0)
    near = [rmap.lane_ids[i] for i in np.sort(rmap.tree.query(region, predicate="intersects"))]
    near = [i for i in near if rmap.lanes[i].drivable]
    for attempt in range(n * 4):
        if len(agents) >= n or not near:
            break
        kind, length, width, _ = AGENT_TYPES[_choose(rng, _TYPE_CDF)]
        length *= rng.uniform(0.9, 1.1)
        on_ego_path = attempt % 3 == 0
        if on_ego_path:  # a leader or a follower on the ego's own path
            ds = rng.uniform(12.0, 60.0) * (1 if rng.random() < 0.65 else -0.6)
            s0 = ego.s + REAR_AXLE_TO_CENTER + ds
            if s0 < 0 or s0 > ego.path.length - 20:
                continue
            path = ego.path
        else:
            lane = near[int(rng.integers(len(near)))]
            path = cached_chain_path(rmap, random_chain_forward(rmap, lane, 220.0, rng))
            s0 = rng.uniform(0.0, rmap.lanes[lane].length)
        centre = path.point_at(s0)
        if _too_close(centre, taken):
            continue
        v_des = speed_profile(path, cfg.default_speed_limit, rng.uniform(0.7, 1.05), cfg.idm)
        k = int(np.clip(s0 // STEP_M, 0, len(v_des) - 1))
        v0 = float(v_des[k] * rng.uniform(0.6, 1.0))
        agents.append((Vehicle(path, s0, v0, length, width, v_des, 0.0, rng.uniform(1.0, 2.0),
                               rng.uniform(1.0, 2.0)), kind))
        taken.append(centre)
    return agents


def _collides(ego_centres: np.ndarray, ego_h: np.ndarray, others: np.ndarray, sizes: np.ndarray) -> bool:
    """Whether the ego box overlaps any agent box (agents approximated as axis-aligned in the ego frame)."""
    if others.shape[1] == 0:
        return False
    d = others[:, :, :2] - ego_centres[:, None, :]
    c, s = np.cos(ego_h)[:, None], np.sin(ego_h)[:, None]
    lon, lat = c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]
    hit = (np.abs(lon) < 0.5 * (EGO_LENGTH + sizes[None, :, 0])) & (np.abs(lat) < 0.5 * (EGO_WIDTH + sizes[None, :, 1]) - 0.3)
    return bool(hit.any())


@dataclass
class _Draw:
    """A drawn scene before its simulation: the ego's path and vehicle, the agents, the timeline."""

    maneuver: str
    path: LanePath
    ego: Vehicle
    agents: list
    anchor_step: int
    steps: int


def draw_scene(rmap: RoadMap, rng: np.random.Generator, cfg: GeneratorConfig = GeneratorConfig(),
               maneuver: str | None = None) -> _Draw | None:
    """Every random choice of a scene (all of the scene's draws from ``rng``), or None when it fails; see
    :func:`finish_scenes`."""
    cands = _candidates(rmap)
    if maneuver is None:
        names = [m for m in MANEUVERS if cands[m]]
        if not names:
            return None
        w = np.array([cfg.maneuver_weights.get(m, 0.0) for m in names]) + 1e-9
        p = w / w.sum()
        maneuver = names[_choose(rng, _choice_cdf(p)) if (p >= 0).all() else int(rng.choice(len(names), p=p))]
    elif not cands.get(maneuver):
        return None
    v_nom = cfg.default_speed_limit * 0.9
    got = _ego_path(rmap, maneuver, rng, v_nom)
    if got is None:
        return None
    path, s_event = got
    v_des = speed_profile(path, cfg.default_speed_limit, rng.uniform(0.75, 1.0), cfg.idm)
    anchor_step = int(round((cfg.warmup_s + HISTORY_STEPS * DT) / DT))
    steps = anchor_step + TRACK_FRAMES - 1
    if maneuver == "straight":
        s_anchor = s_event
    else:
        s_anchor = s_event - rng.uniform(-6.0, 12.0)  # the maneuver starts just ahead (or has just begun)
    k_guess = int(np.clip(s_anchor // STEP_M, 0, len(v_des) - 1))
    standstill = rng.random() < cfg.standstill_prob
    v_init = 0.0 if standstill else float(v_des[k_guess] * rng.uniform(0.75, 1.0))
    s0 = max(0.0, s_anchor - v_init * anchor_step * DT)
    if path.length - s0 < 40.0:
        return None
    v_init = min(v_init, float(v_des[int(np.clip(s0 // STEP_M, 0, len(v_des) - 1))]))
    ego = Vehicle(path, s0, v_init, EGO_LENGTH, EGO_WIDTH, v_des, REAR_AXLE_TO_CENTER,
                  rng.uniform(1.2, 1.8), rng.uniform(1.2, 1.8))
    agents = _spawn_agents(rmap, ego, int(rng.integers(cfg.min_agents, cfg.max_agents + 1)), cfg, rng)
    return _Draw(maneuver, path, ego, agents, anchor_step, steps)


def _assemble(map_ref: MapRef, token: str, d: _Draw, roll: Rollout) -> Scene | None:
    """The scene from a draw and its simulation (no randomness), or None on a collision."""
    path, agents, anchor_step, maneuver = d.path, d.agents, d.anchor_step, d.maneuver
    s_e = roll.s[:, 0]
    xy, h = path.at(s_e)
    ego_poses = np.column_stack([xy, h])  # rear axle, world
    pose0 = ego_poses[anchor_step]
    hist = world_to_ego_poses(ego_poses[anchor_step - HISTORY_STEPS: anchor_step + 1: 5], pose0)
    fut = world_to_ego_poses(ego_poses[anchor_step + 5: anchor_step + FUTURE_STEPS + 1: 5], pose0)
    v0, a0 = float(roll.v[anchor_step, 0]), float(roll.a[anchor_step, 0])
    kappa = float(np.interp(s_e[anchor_step] / STEP_M, np.arange(len(path.curvature)), path.curvature))

    frames = slice(anchor_step, anchor_step + TRACK_FRAMES)
    past = anchor_step - np.arange(PAST_FRAMES) * int(round(PAST_INTERVAL_S / DT))  # now, -0.5 s, ... (backwards)
    ids, types, sizes, poses, vels, past_poses, past_vels = [], [], [], [], [], [], []
    both = np.r_[np.arange(frames.start, frames.stop), past]  # one path lookup for both (it is elementwise)
    for j, (veh, kind) in enumerate(agents, start=1):
        bxy, bh = veh.path.at(roll.s[both, j])
        axy, ah, pxy, ph = bxy[:TRACK_FRAMES], bh[:TRACK_FRAMES], bxy[TRACK_FRAMES:], bh[TRACK_FRAMES:]
        if np.min(np.linalg.norm(axy - pose0[:2], axis=1)) > 100.0:
            continue
        ids.append(f"agent{j}")
        types.append(kind)
        sizes.append((veh.length, veh.width))
        poses.append(np.column_stack([axy, ah]))
        vels.append(roll.v[frames, j][:, None] * np.column_stack([np.cos(ah), np.sin(ah)]))
        past_poses.append(np.column_stack([pxy, ph]))
        past_vels.append(roll.v[past, j][:, None] * np.column_stack([np.cos(ph), np.sin(ph)]))
    n = len(ids)

    def _tracks(p: list, v: list, t: int, interval: float) -> AgentTracks:
        return AgentTracks(ids, types, np.array(sizes).reshape(n, 2),
                           np.stack(p, axis=1) if n else np.zeros((t, 0, 3)),
                           np.stack(v, axis=1) if n else np.zeros((t, 0, 2)), np.ones((t, n), bool), interval)

    tracks = _tracks(poses, vels, TRACK_FRAMES, DT)
    past_tracks = _tracks(past_poses, past_vels, PAST_FRAMES, PAST_INTERVAL_S)
    ego_c = xy[frames] + REAR_AXLE_TO_CENTER * np.column_stack([np.cos(h[frames]), np.sin(h[frames])])
    if _collides(ego_c[: FUTURE_STEPS + 1], h[frames][: FUTURE_STEPS + 1], tracks.poses[: FUTURE_STEPS + 1], tracks.sizes):
        return None

    s_hist0 = s_e[anchor_step - HISTORY_STEPS]
    k0 = int(max(0.0, s_hist0 - 10.0) // STEP_M)
    route_pts = np.array(path.points[k0::2])  # a copy: the path may be shared (cached_chain_path)
    if len(route_pts) < 2:
        return None
    route = Route(path.lanes_between(s_hist0, path.length), route_pts)
    command = navsim_command(route.centerline, pose0)
    scenario = classify_expert(fut, v0)
    return Scene(
        token=token, kind="generated", map_ref=map_ref, ego_pose=pose0, history=hist,
        ego_state=EgoState((v0, 0.0), (a0, v0 * v0 * kappa)), command=command,
        expert=Trajectory(fut), agents=tracks, route=route, scenario=scenario,
        meta={"maneuver": maneuver, "ego_lane": path.lane_ids[path.lane_index[int(s_e[anchor_step] // STEP_M)]]},
        past_agents=past_tracks,
    )


def generate_scene(rmap: RoadMap, map_ref: MapRef, token: str, rng: np.random.Generator,
                   cfg: GeneratorConfig = GeneratorConfig(), maneuver: str | None = None) -> Scene | None:
    """One generated scene (without image), or None when this draw fails (no room, a collision, ...)."""
    return generate_scenes(rmap, map_ref, [(token, rng)], cfg, maneuver)[0]


def generate_scenes(rmap: RoadMap, map_ref: MapRef, draws: list[tuple[str, np.random.Generator]],
                    cfg: GeneratorConfig = GeneratorConfig(), maneuver: str | None = None) -> list[Scene | None]:
    """:func:`generate_scene` for each ``(token, rng)`` of ``draws``, simulated in one pass; the result
    at each position equals that call's (None where that draw fails)."""
    planned = [draw_scene(rmap, rng, cfg, maneuver) for _, rng in draws]
    return finish_scenes(map_ref, [t for t, _ in draws], planned, cfg)


def finish_scenes(map_ref: MapRef, tokens: list[str], planned: list[_Draw | None],
                  cfg: GeneratorConfig = GeneratorConfig()) -> list[Scene | None]:
    """The scenes of :func:`draw_scene`'s draws (None where a draw failed, or its scene has a collision),
    all simulated in one pass; each equals the scene simulated alone."""
    live = [k for k, d in enumerate(planned) if d is not None]
    out: list[Scene | None] = [None] * len(planned)
    if not live:
        return out
    steps = planned[live[0]].steps  # a function of cfg only
    rolls = simulate_many([[planned[k].ego] + [a for a, _ in planned[k].agents] for k in live], steps, DT, cfg.idm)
    for k, roll in zip(live, rolls):
        out[k] = _assemble(map_ref, tokens[k], planned[k], roll)
    return out
