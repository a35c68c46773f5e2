"""PDM-Closed, the reference planner of NAVSIM v1.1's metric caching (``pdm_closed``), re-implemented.

The same steps as ``PDMClosedPlanner.compute_planner_trajectory`` at its first iteration, given the
inputs NAVSIM's map code derives (centreline, route lanes, drivable map, the current lane's speed limit):

1. forecast (``PDMObservation.update``): the objects observed at t0 within 100 m of the ego centre (the
   nearest 50 vehicles, 25 pedestrians, 10 bicycles and 50 static objects), agents moved at constant
   speed along their heading, one occupancy map every 2nd step (step ``t`` sees the map of ``t // 2``);
   objects already overlapping the ego at t0 are ignored from then on;
2. 15 proposals: IDM at 0.2 ... 1.0 of the speed limit (15 m/s without one) along the centreline and its
   -1 m / +1 m parallels, unrolled 40 steps of 0.1 s (``PDMGenerator.generate_proposals``);
3. each proposal simulated (LQR + bicycle, :mod:`.simulation`) and scored by the PDM scorer against the
   forecast; the best (first maximum) is unrolled on to 50 steps (``generate_trajectory``).

PDMGenerator quirks kept: the leading agent is searched every 2nd step only, so step 1 sees the all-zero
initial lead and brakes; one leading-agent row is shared by the proposals of a path, so fields a
proposal does not set keep the previous proposal's values; the driving corridor is the path's vertices
between the ego and the 5 s reach at the top speed (``PDMPath.substring``), buffered by the half width;
the free-road lead sits at the path's end with the ego's half length as its rear.
Red lights (``red_lights``: polygons of on-route lane connectors whose light is red) stop the IDM like
static objects but are no obstacles for the scorer, as in NAVSIM.

Many scenes are planned together (:func:`plan_references`): one generator steps the proposals of all
scenes, one simulation and one metrics batch score them; :func:`plan_reference` is the batch of one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import shapely
import shapely.ops

from . import constants as C
from .constants import ReferencePlannerConfig
from .ego_box import box_coords, ego_coords, polygons
from .observation import Observation
from .scene import ScoringScene, Track
from .simulation import normalize_angle
from .trajectory import HEADING, STATE_SIZE, X, Y

PROGRESS, VELOCITY, LENGTH_REAR = range(3)  # leading-agent row (LeadingAgentIndex)
_DYNAMIC_ORDER = ("vehicle", "pedestrian", "bicycle")


class PDMPaths:
    """Many discrete ``(n_i, 3)`` paths, interpolated by arc length exactly like NAVSIM's ``PDMPath``.

    Each path's heading is unwrapped and its progress accumulated row by row of one padded array (the
    same sequential sums as path by path); for the lookups the paths' progress is one complex key array
    (path index + 1j * progress: numpy orders complex numbers lexicographically, so one ``searchsorted``
    finds every query's segment in its own path).
    """

    def __init__(self, poses: Sequence[np.ndarray]):
        poses = [np.asarray(p, dtype=np.float64) for p in poses]
        self.sizes = np.array([len(p) for p in poses], dtype=np.int64)
        n, width = len(poses), int(self.sizes.max()) if poses else 0
        pad = np.arange(width)[None, :] >= self.sizes[:, None]  # (paths, width): beyond the path's end
        padded = np.zeros((n, width, 3))
        for i, p in enumerate(poses):
            padded[i, :len(p)] = p
            padded[i, len(p):] = p[-1]  # repeated last pose: no heading jump, no length
        padded[..., 2] = np.unwrap(padded[..., 2], axis=1)
        diff = np.stack([np.diff(padded[..., 0], axis=1), np.diff(padded[..., 1], axis=1)])
        progress = np.cumsum(np.concatenate([np.zeros((n, 1)), np.linalg.norm(diff, axis=0)], axis=1), axis=1,
                             dtype=np.float64)
        self._padded, self._pad, self._progress = padded, pad, progress
        keep = ~pad
        self.poses = padded[keep]  # (sum n_i, 3), path after path
        self.progress = progress[keep]
        self.offsets = np.concatenate(([0], np.cumsum(self.sizes)))
        self.path_of = np.repeat(np.arange(n), self.sizes)
        self.length = progress[np.arange(n), self.sizes - 1] if n else np.empty(0)
        self.lines = shapely.linestrings(self.poses[:, :2], indices=self.path_of) if n else np.empty(0, dtype=object)
        self.line_length = shapely.length(self.lines)
        x, y = self.progress, self.poses
        if not np.all(np.diff(progress, axis=1) >= 0):  # what interp1d does with unsorted x (NaN poses only)
            order = np.concatenate([o + np.argsort(x[o:e], kind="mergesort")
                                    for o, e in zip(self.offsets[:-1], self.offsets[1:])])
            x, y = x[order], y[order]
        self._x, self._y = x, y
        self._keys = np.empty(len(x), dtype=np.complex128)
        self._keys.real, self._keys.imag = self.path_of, x

    def interpolate(self, path: np.ndarray, distances: np.ndarray, hint: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
        """``(k, 3)`` poses at ``distances[i]`` along path ``path[i]``, and each query's ``searchsorted``
        index in its path; ``hint``: such indices of nearby earlier queries (found from there by stepping,
        the same index, far fewer comparisons)."""
        d = np.clip(distances, 1e-5, self.length[path])
        off = self.offsets[path]
        x, y = self._x, self._y
        if hint is None:
            query = np.empty(len(d), dtype=np.complex128)
            query.real, query.imag = path, d
            idx = np.searchsorted(self._keys, query) - off
        else:  # the first index whose progress is >= d (x is sorted within each path)
            idx, n = hint.copy(), self.sizes[path]
            while True:
                up = idx < n
                up[up] = x[off[up] + idx[up]] < d[up]
                down = idx > 0
                down[down] = x[off[down] + idx[down] - 1] >= d[down]
                if not (up.any() or down.any()):
                    break
                idx += up
                idx -= down
        lo = off + idx.clip(1, self.sizes[path] - 1) - 1
        hi = lo + 1
        slope = (y[hi] - y[lo]) / (x[hi] - x[lo])[:, None]
        out = slope * (d - x[lo])[:, None] + y[lo]
        out[..., 2] = normalize_angle(out[..., 2])
        out[np.isnan(out)] = 0.0
        return out, idx

    def project(self, path: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """Distance along path ``path[i]`` of its point nearest to ``xy[i]``."""
        if len(path) == 0:
            return np.empty(0)
        return shapely.line_locate_point(self.lines[path], shapely.points(np.asarray(xy).reshape(-1, 2)))

    def substring(self, start: np.ndarray, end: np.ndarray) -> np.ndarray:
        """Per path, its own vertices between two distances (falling back to shapely's substring)."""
        start, end = np.clip(start, 0.0, self.length), np.clip(end, 0.0, self.length)
        inside = (start[:, None] <= self._progress) & (self._progress <= end[:, None]) & ~self._pad
        count = inside.sum(axis=1)
        out = np.empty(len(count), dtype=object)
        many = count > 1
        if many.any():
            sel = inside & many[:, None]
            out[many] = shapely.linestrings(self._padded[sel][:, :2],
                                            indices=np.repeat(np.arange(many.sum()), count[many]))
        for i in np.flatnonzero(~many):
            out[i] = shapely.ops.substring(self.lines[i], start[i], end[i])
        return out


def parallel_poses(poses: np.ndarray, offset: float) -> np.ndarray:
    """``parallel_discrete_path``: the path shifted ``offset`` metres to its left."""
    theta = poses[:, 2] + np.pi / 2
    return np.stack([poses[:, 0] + np.cos(theta) * offset, poses[:, 1] + np.sin(theta) * offset, poses[:, 2]],
                    axis=1)


# ---- 1. forecast ------------------------------------------------------------------------------------


def forecast_tracks(tracks: tuple[Track, ...] | list[Track], initial_state: np.ndarray,
                    config: ReferencePlannerConfig) -> tuple[Track, ...]:
    """PDM-Closed's constant-velocity forecast of the objects observed at t0, as 51 frames of tracks.

    Static objects first, then vehicles, pedestrians, bicycles (each nearest first), the order of NAVSIM's
    occupancy maps. Frame ``t`` holds the forecast at ``config.observation_sample_res * (t // res)`` steps.
    """
    h = float(initial_state[HEADING])
    center = initial_state[:2] + C.REAR_AXLE_TO_CENTER * np.array([np.cos(h), np.sin(h)])
    seen = [t for t in tracks if np.isfinite(t.states[0]).all()]
    seen = [t for t in seen if np.hypot(*(t.states[0, :2] - center)) <= config.map_radius]
    if not seen:
        return ()
    dist = lambda t: float(np.sum((t.states[0, :2] - center) ** 2.0) ** 0.5)
    static = sorted((t for t in seen if not t.is_agent), key=dist)[:config.max_static_objects]
    groups = [static]
    for kind, cap in zip(_DYNAMIC_ORDER, config.max_dynamic_objects):
        groups.append(sorted((t for t in seen if t.type == kind), key=dist)[:cap])
    # the t0 box is forecast: its size too, where a track's size changes over the frames
    chosen = [t if t.sizes is None else replace(t, length=float(t.sizes[0, 0]), width=float(t.sizes[0, 1]), sizes=None)
              for g in groups for t in g]
    # objects overlapping the ego at t0 are "collided" and ignored by the planner from then on
    ego_poly = polygons(ego_coords(initial_state[None, None, :3]))[0, 0]
    first = np.array([t.states[0] for t in chosen])
    obj_polys = polygons(box_coords(first[:, :2], first[:, 2], np.array([t.length for t in chosen]) / 2.0,
                                    np.array([t.width for t in chosen]) / 2.0))
    keep = ~shapely.intersects(obj_polys, ego_poly)
    res = config.observation_sample_res
    samples = (np.arange(C.NUM_OBSERVATION_FRAMES) // res) * res
    out = []
    for t, s0, k in zip(chosen, first, keep):
        if not k:
            continue
        states = np.repeat(s0[None], C.NUM_OBSERVATION_FRAMES, axis=0)
        if t.is_agent:
            vx, vy = s0[3], s0[4]
            speed = float(np.hypot(vx, vy))
            forward = np.abs(normalize_angle(s0[2] - np.arctan2(vy, vx))) < np.pi / 2
            heading = s0[2] if forward else normalize_angle(s0[2] + np.pi)
            dxy = np.array([np.cos(heading) * speed, np.sin(heading) * speed])
            delta_t = samples.astype(np.float64) * C.DT
            states[:, :2] = s0[:2] + delta_t[:, None] * dxy
        else:
            states[:, 3:] = 0.0
        out.append(replace(t, states=states))
    return tuple(out)


# ---- 2. proposals ---------------------------------------------------------------------------------


@dataclass
class PlanningInputs:
    """What PDM-Closed plans on: the scene's map, route and centreline, and the forecast observation."""

    scene: ScoringScene
    initial_state: np.ndarray
    observation: Observation  # the forecast
    speed_limit_mps: float | None
    red_lights: tuple = ()  # polygons of the on-route lane connectors whose light is red at t0


def planning_inputs(prepared, config: ReferencePlannerConfig | None = None,
                    detections: tuple[Track, ...] | None = None, red_lights: tuple = ()) -> PlanningInputs:
    """The forecast for a prepared scene (``PreparedScene``): its objects at t0 (the first state row of
    ``detections``, by default of the scene's tracks), not its logged future. ``red_lights``: polygons of
    the on-route lane connectors whose traffic light is red at t0 (PDM-Closed stops before them; one the
    ego already stands inside is ignored, as NAVSIM ignores it)."""
    return planning_inputs_many([prepared], config, [detections], [red_lights])[0]


def planning_inputs_many(prepared: Sequence, config: ReferencePlannerConfig | None = None,
                         detections: Sequence[tuple[Track, ...] | None] | None = None,
                         red_lights: Sequence[tuple] | None = None) -> list[PlanningInputs]:
    """:func:`planning_inputs` of many scenes (the forecasts' observations built in one batch)."""
    config = config or ReferencePlannerConfig()
    prepared = list(prepared)
    detections = [None] * len(prepared) if detections is None else list(detections)
    red_lights = [()] * len(prepared) if red_lights is None else list(red_lights)
    forecasts = [forecast_tracks(p.scene.tracks if d is None else d, p.initial_state, config)
                 for p, d in zip(prepared, detections, strict=True)]
    out = []
    for p, o, red in zip(prepared, Observation.from_tracks_many(forecasts), red_lights, strict=True):
        if red:
            ego_poly = polygons(ego_coords(p.initial_state[None, None, :3]))[0, 0]
            red = tuple(q for q in red if not (shapely.intersects(q, ego_poly) and shapely.within(ego_poly, q)))
        out.append(PlanningInputs(p.scene, p.initial_state, o, p.scene.speed_limit_mps, tuple(red)))
    return out


class ProposalGenerator:
    """``PDMGenerator`` for a batch of scenes: the IDM proposals of every scene's lateral paths, stepped
    together (one numpy / shapely call per step for all scenes and proposals); ``extend`` completes each
    scene's chosen proposal.

    Rows are scene-major, then lateral path, then speed fraction (``row = (s * paths + lat) * fractions +
    lon``). What does not depend on the previous step is computed once before the loop: the corridor of
    each path, the obstacles inside it in each frame the leading agent is searched in, and their progress
    along the path; the loop keeps only the IDM update, the interpolation of the new progress and, every
    2nd step, the distances from the ego boxes to the obstacles ahead.
    """

    def __init__(self, inputs: Sequence[PlanningInputs], config: ReferencePlannerConfig):
        self.config = config
        self.inputs = list(inputs)
        fractions = np.asarray(config.speed_limit_fractions, dtype=np.float64)
        self.n_lon = len(fractions)
        self.n_lat = 1 + len(config.lateral_offsets)
        n_scenes = len(self.inputs)
        limits = [i.speed_limit_mps if i.speed_limit_mps is not None else config.fallback_target_velocity
                  for i in self.inputs]
        self.targets = fractions[None] * np.asarray(limits, dtype=np.float64).reshape(-1, 1)  # (scenes, fractions)
        centerlines = [np.asarray(i.scene.centerline, dtype=np.float64) for i in self.inputs]
        self.paths = PDMPaths([pose for c in centerlines
                               for pose in [c] + [parallel_poses(c, o) for o in config.lateral_offsets]])
        per_scene = self.n_lat * self.n_lon
        n = n_scenes * per_scene
        steps = config.trajectory_poses + 1
        self.states = np.zeros((n, steps, STATE_SIZE))
        self.idm = np.zeros((n, steps, 2))  # progress, velocity
        self.lead = np.zeros((n, steps, 3))  # progress, velocity, rear length
        self._row_path = np.arange(n) // self.n_lon
        self._row_target = np.repeat(self.targets[:, None], self.n_lat, axis=1).reshape(-1)
        inits = np.array([i.initial_state for i in self.inputs]).reshape(n_scenes, STATE_SIZE)
        rear_axles = np.repeat(inits[:, :2], self.n_lat, axis=0)
        self._start = self.paths.project(np.arange(len(rear_axles)), rear_axles)
        self.idm[:, 0, PROGRESS] = self._start[self._row_path]
        self.idm[:, 0, VELOCITY] = np.repeat(inits[:, 3], per_scene)
        self.states[:, 0, :3], self._segment = self.paths.interpolate(self._row_path, self.idm[:, 0, PROGRESS])
        self._obstacles()
        rows = np.arange(n)
        for t in range(1, config.proposal_poses + 1):
            self._step(rows, rows - rows % self.n_lon, t)

    @property
    def proposals(self) -> np.ndarray:
        """``(scenes, 15, 41, 11)`` proposal states (x, y, heading set), lateral path outer, speed inner."""
        n_props = self.n_lat * self.n_lon
        return self.states[:, :self.config.proposal_poses + 1].reshape(len(self.inputs), n_props, -1, STATE_SIZE)

    # ---- what does not change over the steps

    def _obstacles(self) -> None:
        """Per leading-agent frame, the obstacles inside each path's corridor, in NAVSIM's order (the
        frame's objects by track, then the red lights), with their progress along the path."""
        c = self.config
        n_paths = len(self.paths.sizes)
        frames = [t for t in range(1, c.trajectory_poses + 1) if t % c.leading_agent_update_rate == 0]
        lead_frame = np.zeros(C.NUM_OBSERVATION_FRAMES, dtype=bool)
        lead_frame[[f for f in frames if f < C.NUM_OBSERVATION_FRAMES]] = True
        # every scene's obstacles: its objects in the leading-agent frames, then its red lights (every frame)
        cols = []  # scene, frame (-1: every frame), order, box coords, light polygon, agent, speed, heading, light
        for s, inp in enumerate(self.inputs):
            obs = inp.observation
            ent = np.flatnonzero(lead_frame[obs.entry_frame])
            lights = np.array(list(inp.red_lights), dtype=object).reshape(-1)
            n_ent, n_light = len(ent), len(lights)
            if n_ent + n_light == 0:
                continue
            tr = obs.entry_track[ent]
            cols.append((
                np.full(n_ent + n_light, s), np.concatenate([obs.entry_frame[ent], np.full(n_light, -1)]),
                np.concatenate([tr, len(obs.is_agent) + np.arange(n_light)]),
                np.concatenate([obs.entry_coords[ent], np.zeros((n_light, 5, 2))]),
                np.concatenate([np.full(n_ent, None, dtype=object), lights]),
                np.concatenate([obs.is_agent[tr], np.zeros(n_light, dtype=bool)]),
                np.concatenate([obs.first_speed[tr], np.zeros(n_light)]),
                np.concatenate([obs.first_heading[tr], np.zeros(n_light)]),
                np.concatenate([np.zeros(n_ent, dtype=bool), np.ones(n_light, dtype=bool)]),
            ))
        if cols:
            scene, frame, order, coords, light_polys, agent, speed, heading, light = (
                np.concatenate(col) for col in zip(*cols))
        else:
            scene, frame, order = (np.empty(0, np.int64),) * 3
            coords, light_polys = np.empty((0, 5, 2)), np.empty(0, dtype=object)
            agent, speed, heading, light = np.zeros(0, bool), np.zeros(0), np.zeros(0), np.zeros(0, bool)
        # the geometric work once per distinct obstacle geometry of a scene (a static or stopped object has the
        # same box in every frame): obstacle i has geometry ``inverse[i]``, first seen as obstacle ``first[g]``
        if len(scene):
            key = np.zeros((len(scene), 12))
            key[:, 0], key[:, 1] = scene, light
            key[light, 2] = np.arange(light.sum())
            key[~light, 2:] = coords[~light].reshape(-1, 10)
            _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
            inverse = inverse.reshape(-1)
        else:
            first, inverse = np.empty(0, np.int64), np.empty(0, np.int64)
        geoms = light_polys[first]  # the observation's polygons, as it makes them (boxes from their coords)
        box = ~light[first]
        geoms[box] = polygons(coords[first[box]])
        centroids = shapely.get_coordinates(shapely.centroid(geoms)).reshape(-1, 2)
        # the corridor: the path's vertices between the ego and the 5 s reach at the top speed, buffered by
        # the half width; only for the paths with an obstacle whose box comes near the line's box (the
        # square-capped buffer stays within half width * sqrt(2) of it)
        reach = np.abs(np.max(self.targets, axis=1)) * c.trajectory_poses * C.DT if len(self.inputs) else np.empty(0)
        lines = self.paths.substring(self._start, self._start + np.repeat(reach, self.n_lat))
        path = (scene[first][:, None] * self.n_lat + np.arange(self.n_lat)[None]).reshape(-1)
        geom = np.repeat(np.arange(len(first)), self.n_lat)
        if len(geom):
            margin = 1.5 * C.EGO_WIDTH / 2
            lb, ob = shapely.bounds(lines)[path], shapely.bounds(geoms)[geom]
            near = ((ob[:, 0] <= lb[:, 2] + margin) & (ob[:, 2] >= lb[:, 0] - margin)
                    & (ob[:, 1] <= lb[:, 3] + margin) & (ob[:, 3] >= lb[:, 1] - margin))
            path, geom = path[near], geom[near]
            corridors = np.empty(n_paths, dtype=object)
            need = np.unique(path)
            corridors[need] = shapely.buffer(lines[need], C.EGO_WIDTH / 2, cap_style="square")
            keep = shapely.intersects(geoms[geom], corridors[path])
            path, geom = path[keep], geom[keep]
        progress = self.paths.project(path, centroids[geom])
        # back to the obstacles: each kept (path, geometry) pair for every obstacle of that geometry
        members = np.argsort(inverse, kind="stable")
        size = np.bincount(inverse, minlength=len(first))
        start = np.concatenate(([0], np.cumsum(size)))[:-1]
        per_pair = size[geom]
        obj = members[np.repeat(start[geom] - (np.cumsum(per_pair) - per_pair), per_pair) + np.arange(per_pair.sum())]
        path, progress = np.repeat(path, per_pair), np.repeat(progress, per_pair)
        frame, order = frame[obj], order[obj]
        self._obs_polys, self._obs_agent, self._obs_speed = geoms[inverse[obj]], agent[obj], speed[obj]
        self._obs_heading, self._obs_light = heading[obj], light[obj]
        self._obs_progress = progress
        # per frame: the obstacles sorted by (path, order), and each path's slice of them
        self._frame_obstacles = {}
        for t in frames:
            sel = np.flatnonzero((frame == t) | (frame == -1))
            sel = sel[np.lexsort((order[sel], path[sel]))]
            counts = np.bincount(path[sel], minlength=n_paths)
            self._frame_obstacles[t] = (sel, np.concatenate(([0], np.cumsum(counts)))[:-1], counts)

    # ---- one step

    def _step(self, rows: np.ndarray, group_start: np.ndarray, t: int) -> None:
        """Step ``t`` of ``rows``; ``group_start[i]``: the first row of row i's leading-agent group (the
        proposals sharing one leading-agent row)."""
        self._update_lead(rows, group_start, t)
        c = self.config
        x, v = self.idm[rows, t - 1, PROGRESS], self.idm[rows, t - 1, VELOCITY]
        x_lead, v_lead, l_r = self.lead[rows, t, PROGRESS], self.lead[rows, t, VELOCITY], self.lead[rows, t, LENGTH_REAR]
        target = self._row_target[rows]
        s_star = c.min_gap_to_lead_agent + v * c.headway_time + (v * (v - v_lead)) / (2 * np.sqrt(c.accel_max * c.decel_max))
        s_alpha = np.maximum(x_lead - x - l_r, c.min_gap_to_lead_agent)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            v_dot = c.accel_max * (1 - (v / target) ** c.acceleration_exponent - (s_star / s_alpha) ** 2)
        v_dot = np.clip(v_dot, -c.decel_max, c.accel_max)
        self.idm[rows, t, PROGRESS] = x + C.DT * v
        self.idm[rows, t, VELOCITY] = v + C.DT * v_dot
        self.states[rows, t, :3], self._segment[rows] = self.paths.interpolate(
            self._row_path[rows], self.idm[rows, t, PROGRESS], self._segment[rows])

    def _update_lead(self, rows: np.ndarray, group_start: np.ndarray, t: int) -> None:
        if t % self.config.leading_agent_update_rate != 0:
            self.lead[rows, t] = self.lead[rows, t - 1]
            return
        n = len(rows)
        path = self._row_path[rows]
        ego_progress = self.idm[rows, t - 1, PROGRESS]
        sel, first, counts = self._frame_obstacles[t]
        per_row = counts[path]
        pair_row = np.repeat(np.arange(n), per_row)
        starts = np.cumsum(per_row) - per_row
        pair_obj = sel[np.repeat(first[path] - starts, per_row) + np.arange(len(pair_row))]
        ahead = self._obs_progress[pair_obj] > ego_progress[pair_row]
        pair_row, pair_obj = pair_row[ahead], pair_obj[ahead]
        has = np.zeros(n, dtype=bool)
        has[pair_row] = True
        progress = self.paths.line_length[path]  # free road: the path's end, with the ego's half length as rear
        velocity = np.zeros(n)
        vel_set = np.zeros(n, dtype=bool)
        if len(pair_row):
            with_obj = np.flatnonzero(has)
            box_of = np.zeros(n, dtype=np.int64)
            box_of[with_obj] = np.arange(len(with_obj))
            ego_polys = polygons(ego_coords(self.states[rows[with_obj], t - 1, :3][None]))[0]
            dist = shapely.distance(ego_polys[box_of[pair_row]], self._obs_polys[pair_obj])
            # np.argmin per row: the first minimum in NAVSIM's candidate order (NaN counts as smallest)
            order = np.lexsort((np.where(np.isnan(dist), -np.inf, dist), pair_row))
            head = np.ones(len(order), dtype=bool)
            head[1:] = pair_row[order][1:] != pair_row[order][:-1]
            best = order[head]
            r, j = pair_row[best], pair_obj[best]
            progress[r] = ego_progress[r] + dist[best]
            rel = normalize_angle(self._obs_heading[j] - self.states[rows[r], t - 1, HEADING])
            velocity[r] = np.where(self._obs_agent[j], self._obs_speed[j] * np.cos(rel), 0.0)
            vel_set[r] = ~self._obs_light[j]  # a red light leaves the velocity field as it was (quirk)
        # one leading-agent row per group, filled proposal by proposal: a field a proposal does not set
        # keeps the previous proposal's value, 0 for the group's first (quirk)
        self.lead[rows, t, PROGRESS] = progress
        self.lead[rows, t, VELOCITY] = _carried(velocity, vel_set, rows, group_start)
        self.lead[rows, t, LENGTH_REAR] = _carried(np.full(n, C.EGO_LENGTH / 2), ~has, rows, group_start)

    def extend(self, best: np.ndarray) -> np.ndarray:
        """Unroll each scene's proposal ``best[s]`` to the trajectory horizon: ``(scenes, 51, 3)`` world-frame
        rear-axle poses."""
        rows = np.arange(len(self.inputs)) * self.n_lat * self.n_lon + np.asarray(best, dtype=np.int64)
        for t in range(self.config.proposal_poses + 1, self.config.trajectory_poses + 1):
            self._step(rows, rows, t)
        return self.states[rows][..., [X, Y, HEADING]].copy()


def _carried(values: np.ndarray, is_set: np.ndarray, rows: np.ndarray, group_start: np.ndarray) -> np.ndarray:
    """Each row's value where set, else the value of the last earlier row of its group that set it, else 0."""
    last = np.maximum.accumulate(np.where(is_set, np.arange(len(rows)), -1))
    valid = (last >= 0) & (rows[np.maximum(last, 0)] >= group_start)
    return np.where(valid, values[np.maximum(last, 0)], 0.0)


def unroll_proposals(prepared, config: ReferencePlannerConfig | None = None) -> np.ndarray:
    """``(15, 41, 11)`` PDM-Closed proposals of a prepared scene (lateral path outer, speed inner)."""
    config = config or ReferencePlannerConfig()
    return ProposalGenerator([planning_inputs(prepared, config)], config).proposals[0]


# ---- 3. choose ------------------------------------------------------------------------------------


def planning_scene(prepared, inputs: PlanningInputs):
    """The prepared scene PDM-Closed scores its proposals in: same map, route, centreline; the forecast."""
    return replace(prepared, observation=inputs.observation, reference=None)


def plan_references(prepared: Sequence, config: ReferencePlannerConfig | None = None,
                    detections: Sequence[tuple[Track, ...] | None] | None = None,
                    red_lights: Sequence[tuple] | None = None) -> list[np.ndarray]:
    """PDM-Closed's trajectories for prepared scenes, planned together: per scene ``(51, 3)`` rear-axle
    poses at t0 + k * 0.1 s. The proposals of all scenes are unrolled in one batch, simulated in one batch
    and scored in one metrics batch, each scene's against its own forecast; the best of each scene (its
    first maximum) is unrolled on to 5 s.

    ``detections[i]``: the objects PDM-Closed observes at t0 in scene i, when they differ from the first
    frame of the scene's tracks (NAVSIM plans on the log's raw boxes, the tracks are their 10 Hz
    interpolation); ``red_lights[i]``: see :func:`planning_inputs`."""
    from .engine import aggregate, metrics_of_scenes
    from .errors import ScoringError
    from .simulation import simulate

    config = config or ReferencePlannerConfig()
    prepared = list(prepared)
    if not prepared:
        return []
    inputs = planning_inputs_many(prepared, config, detections, red_lights)
    gen = ProposalGenerator(inputs, config)
    proposals = gen.proposals
    n_props = proposals.shape[1]
    with np.errstate(all="ignore"):  # a diverging proposal is refused below, not warned about
        states = simulate(proposals.reshape(-1, *proposals.shape[2:]),
                          np.repeat(np.array([i.initial_state for i in inputs]), n_props, axis=0))
    states = states.reshape(len(inputs), n_props, *states.shape[1:])
    if not np.isfinite(states).all():
        raise ScoringError("simulation of the reference planner's proposals diverged (non-finite states; "
                           "are the poses absurdly large?)")
    scored = metrics_of_scenes([planning_scene(p, i) for p, i in zip(prepared, inputs)], list(states))
    best = np.array([int(np.argmax(aggregate(m).score)) for m in scored], dtype=np.int64)
    return list(gen.extend(best))


def plan_reference(prepared, config: ReferencePlannerConfig | None = None,
                   detections: tuple[Track, ...] | None = None, red_lights: tuple = ()) -> np.ndarray:
    """PDM-Closed's trajectory for one prepared scene (:func:`plan_references` of one scene)."""
    return plan_references([prepared], config, [detections], [red_lights])[0]
