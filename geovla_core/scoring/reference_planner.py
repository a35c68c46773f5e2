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
"""

from __future__ import annotations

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
from .trajectory import HEADING, STATE_SIZE, X, Y, _interp_linear

PROGRESS, VELOCITY, LENGTH_REAR = range(3)  # leading-agent row (LeadingAgentIndex)
_DYNAMIC_ORDER = ("vehicle", "pedestrian", "bicycle")


class PDMPath:
    """A discrete ``(n, 3)`` path, interpolated by arc length exactly like NAVSIM's ``PDMPath``."""

    def __init__(self, poses: np.ndarray):
        poses = np.asarray(poses, dtype=np.float64)
        self.discrete = poses
        self.poses = poses.copy()
        self.poses[:, 2] = np.unwrap(self.poses[:, 2], axis=0)
        diff = np.concatenate(([np.diff(poses[:, 0])], [np.diff(poses[:, 1])]), axis=0)
        self.progress = np.cumsum(np.append(0.0, np.linalg.norm(diff, axis=0)), dtype=np.float64)
        self.length = float(self.progress[-1])
        self.linestring = shapely.linestrings(self.poses[:, :2])
        order = np.argsort(self.progress, kind="mergesort")  # what interp1d does with unsorted x
        self._x, self._y = self.progress[order], self.poses[order]

    def interpolate(self, distances: np.ndarray) -> np.ndarray:
        d = np.clip(np.atleast_1d(np.asarray(distances, dtype=np.float64)), 1e-5, self.length)
        out = _interp_linear(self._x, self._y, d)
        out[..., 2] = normalize_angle(out[..., 2])
        out[np.isnan(out)] = 0.0
        return out

    def project(self, xy: np.ndarray) -> np.ndarray:
        return shapely.line_locate_point(self.linestring, shapely.points(np.asarray(xy).reshape(-1, 2)))

    def substring(self, start: float, end: float) -> shapely.LineString:
        """The path's own vertices between two distances (falling back to shapely's substring)."""
        start, end = np.clip(start, 0.0, self.length), np.clip(end, 0.0, self.length)
        inside = (start <= self.progress) & (self.progress <= end)
        if inside.sum() > 1:
            return shapely.LineString(self.poses[inside, :2])
        return shapely.ops.substring(self.linestring, start, end)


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
    config = config or ReferencePlannerConfig()
    init = prepared.initial_state
    forecast = forecast_tracks(prepared.scene.tracks if detections is None else detections, init, config)
    ego_poly = polygons(ego_coords(init[None, None, :3]))[0, 0]
    lights = tuple(p for p in red_lights if not (shapely.intersects(p, ego_poly) and shapely.within(ego_poly, p)))
    return PlanningInputs(prepared.scene, init, Observation.from_tracks(forecast), prepared.scene.speed_limit_mps,
                          lights)


class ProposalGenerator:
    """``PDMGenerator``: IDM proposals along the lateral paths; ``extend`` completes the chosen one."""

    def __init__(self, inputs: PlanningInputs, config: ReferencePlannerConfig):
        self.config = config
        self.inputs = inputs
        obs = inputs.observation
        limit = inputs.speed_limit_mps
        fractions = np.asarray(config.speed_limit_fractions, dtype=np.float64)
        self.targets = fractions * (limit if limit is not None else config.fallback_target_velocity)
        self.n_lon = len(self.targets)
        centerline = inputs.scene.centerline
        self.paths = [PDMPath(centerline)] + [PDMPath(parallel_poses(centerline, o)) for o in config.lateral_offsets]
        n = len(self.paths) * self.n_lon
        steps = config.trajectory_poses + 1
        self.states = np.zeros((n, steps, STATE_SIZE))
        self.idm = np.zeros((n, steps, 2))  # progress, velocity
        self.lead = np.zeros((n, steps, 3))  # progress, velocity, rear length
        self._corridor: dict[int, shapely.Geometry] = {}
        rear_axle = inputs.initial_state[:2]
        for lat, path in enumerate(self.paths):
            rows = self._rows(lat)
            progress0 = float(path.project(rear_axle)[0])
            self.idm[rows, 0] = (progress0, inputs.initial_state[3])
            self.states[rows, 0, :3] = path.interpolate([progress0])[0]
        self._present = [np.flatnonzero(obs.frame_entries[:, t] >= 0) for t in range(obs.frame_entries.shape[1])]
        self._red_polys = np.array(list(inputs.red_lights), dtype=object)
        for lat in range(len(self.paths)):
            for t in range(1, config.proposal_poses + 1):
                self._step(lat, self._rows(lat), t)

    def _rows(self, lat: int) -> np.ndarray:
        return np.arange(lat * self.n_lon, (lat + 1) * self.n_lon)

    @property
    def proposals(self) -> np.ndarray:
        """``(15, 41, 11)`` proposal states (x, y, heading set), lateral path outer, speed fraction inner."""
        return self.states[:, :self.config.proposal_poses + 1]

    def _step(self, lat: int, rows: np.ndarray, t: int) -> None:
        self._update_lead(lat, rows, t)
        c = self.config
        x, v = self.idm[rows, t - 1, PROGRESS], self.idm[rows, t - 1, VELOCITY]
        x_lead, v_lead, l_r = self.lead[rows, t, PROGRESS], self.lead[rows, t, VELOCITY], self.lead[rows, t, LENGTH_REAR]
        target = self.targets[rows - lat * self.n_lon]
        s_star = c.min_gap_to_lead_agent + v * c.headway_time + (v * (v - v_lead)) / (2 * np.sqrt(c.accel_max * c.decel_max))
        s_alpha = np.maximum(x_lead - x - l_r, c.min_gap_to_lead_agent)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            v_dot = c.accel_max * (1 - (v / target) ** c.acceleration_exponent - (s_star / s_alpha) ** 2)
        v_dot = np.clip(v_dot, -c.decel_max, c.accel_max)
        self.idm[rows, t, PROGRESS] = x + C.DT * v
        self.idm[rows, t, VELOCITY] = v + C.DT * v_dot
        self.states[rows, t, :3] = self.paths[lat].interpolate(self.idm[rows, t, PROGRESS])

    def _corridor_of(self, lat: int, row: int):
        if lat not in self._corridor:
            start = self.idm[row, 0, PROGRESS]
            end = start + abs(float(np.max(self.targets))) * self.config.trajectory_poses * C.DT
            line = self.paths[lat].substring(start, end)
            self._corridor[lat] = line.buffer(C.EGO_WIDTH / 2, cap_style="square")
        return self._corridor[lat]

    def _update_lead(self, lat: int, rows: np.ndarray, t: int) -> None:
        if t % self.config.leading_agent_update_rate != 0:
            self.lead[rows, t] = self.lead[rows, t - 1]
            return
        obs = self.inputs.observation
        path = self.paths[lat]
        entries = obs.frame_entries[self._present[t], t]
        corridor = self._corridor_of(lat, rows[0])
        if len(entries):
            entries = entries[shapely.intersects(obs.entry_polygons[entries], corridor)]
        obj_polys, obj_xy = obs.entry_polygons[entries], obs.entry_centroids[entries]
        tracks = obs.entry_track[entries]
        lights = self._red_polys[shapely.intersects(self._red_polys, corridor)] if len(self._red_polys) else self._red_polys
        if len(lights):  # red lights: after the objects, as in NAVSIM's occupancy map; no velocity
            obj_polys = np.concatenate([obj_polys, lights])
            obj_xy = np.concatenate([obj_xy, shapely.get_coordinates(shapely.centroid(lights))])
            tracks = np.concatenate([tracks, np.full(len(lights), -1)])
        entries = np.arange(len(obj_polys))  # candidates now index obj_polys / tracks
        obj_progress = path.project(obj_xy) if len(entries) else np.empty(0)
        row_values = np.zeros(3)  # one row for all proposals of the path: unset fields carry over (quirk)
        ego_polys = None
        for i, r in enumerate(rows):
            ego_progress = self.idm[r, t - 1, PROGRESS]
            ahead = obj_progress > ego_progress
            if ahead.any():
                cand = entries[ahead]
                if ego_polys is None:  # the boxes of all rows at once (same polygons as one by one)
                    ego_polys = polygons(ego_coords(self.states[rows, t - 1, :3][None]))[0]
                dist = shapely.distance(ego_polys[i], obj_polys[cand])
                j = int(np.argmin(dist))
                row_values[PROGRESS] = ego_progress + dist[j]
                track = tracks[cand[j]]
                if track < 0:
                    pass  # a red light: the velocity field keeps the previous proposal's value (quirk)
                elif obs.is_agent[track]:
                    rel = normalize_angle(obs.first_heading[track] - self.states[r, t - 1, HEADING])
                    row_values[VELOCITY] = obs.first_speed[track] * np.cos(rel)
                else:
                    row_values[VELOCITY] = 0.0
            else:
                row_values[PROGRESS] = path.linestring.length
                row_values[LENGTH_REAR] = C.EGO_LENGTH / 2
            self.lead[r, t] = row_values

    def extend(self, best: int) -> np.ndarray:
        """Unroll proposal ``best`` to the trajectory horizon; ``(51, 3)`` world-frame rear-axle poses."""
        lat = best // self.n_lon
        rows = np.array([best])
        for t in range(self.config.proposal_poses + 1, self.config.trajectory_poses + 1):
            self._step(lat, rows, t)
        return self.states[best][:, [X, Y, HEADING]].copy()


def unroll_proposals(prepared, config: ReferencePlannerConfig | None = None) -> np.ndarray:
    """``(15, 41, 11)`` PDM-Closed proposals of a prepared scene (lateral path outer, speed inner)."""
    config = config or ReferencePlannerConfig()
    return ProposalGenerator(planning_inputs(prepared, config), config).proposals


# ---- 3. choose ------------------------------------------------------------------------------------


def planning_scene(prepared, inputs: PlanningInputs):
    """The prepared scene PDM-Closed scores its proposals in: same map, route, centreline; the forecast."""
    return replace(prepared, observation=inputs.observation, reference=None)


def plan_reference(prepared, config: ReferencePlannerConfig | None = None,
                   detections: tuple[Track, ...] | None = None, red_lights: tuple = ()) -> np.ndarray:
    """PDM-Closed's trajectory for a prepared scene: ``(51, 3)`` rear-axle poses at t0 + k * 0.1 s.

    ``detections``: the objects PDM-Closed observes at t0, when they differ from the first frame of the
    scene's tracks (NAVSIM plans on the log's raw boxes, the tracks are their 10 Hz interpolation)."""
    from .engine import aggregate, metrics_of_states
    from .simulation import simulate

    config = config or ReferencePlannerConfig()
    inputs = planning_inputs(prepared, config, detections, red_lights)
    gen = ProposalGenerator(inputs, config)
    states = simulate(gen.proposals, inputs.initial_state)
    best = int(np.argmax(aggregate(metrics_of_states(planning_scene(prepared, inputs), states)).score))
    return gen.extend(best)

