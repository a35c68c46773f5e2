"""The neutral scoring scene: everything NAVSIM's metric cache holds for one scene, as plain arrays.

The on-disk form is the fixture format ``navsim-ref-scene/1`` (see
``tests/data/navsim-fixtures/README.md``), so NAVSIM-shaped data scores directly:

* ``map.polygons``: ``{id, layer, exterior, interiors?}`` with ``layer`` one of :data:`LAYERS`;
* ``route_lane_ids``: on-route lane and lane-connector ids; ``centerline``: ``[x, y, heading]`` rows;
* ``ego``: the initial state at the rear axle (``x, y, heading`` world frame, ``vx, vy, ax, ay`` in the
  ego body frame, ``time_us``; optional steering angle/rate, angular velocity/acceleration);
* ``tracks``: ``{track_token, type, length, width, height?, states, sizes?}`` with 51 states ``[x, y, heading,
  vx, vy]`` of the box centre (world-frame velocity) at 0.0 ... 5.0 s, ``null`` where absent; ``sizes``
  (optional): 51 ``[length, width]`` (``null`` where absent) for a box whose size changes over the frames;
* ``reference_trajectory`` (optional): 41 rear-axle states ``[x, y, heading, ...]`` at t0 + k * 0.1 s,
  PDM-Closed's output (its 51 states may be given; further columns, when given: ``vx, vy, ax, ay`` in the ego
  body frame and the tire steering angle, which NAVSIM interpolates with the poses); without it the built-in
  PDM-Closed plans one;
* ``reference_time_us`` (optional): the reference states' own times, one increasing integer microsecond time per
  state (2 or more states then), for a stored trajectory off that grid: the scorer samples those states at
  NAVSIM's query times, as NAVSIM samples a metric cache's trajectory;
* ``agent_trajectory`` (optional): a trajectory to score (the fixtures' "proposal 1"), ``[x, y, heading]``
  rows in the ego rear-axle frame at ``agent_interval_s`` (default 0.5 s);
* ``expert_trajectory`` (optional): the logged human driver's future, same frame, at
  ``expert_interval_s`` (default 0.5 s): the ground truth of the open-loop metrics and the "human agent";
* ``speed_limit_mps`` (optional): the route's speed limit for the reference planner.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .constants import LAYERS, NUM_OBSERVATION_FRAMES, NUM_STATES, OBJECT_TYPES
from .errors import SceneFormatError

SCENE_FORMAT = "navsim-ref-scene/1"


@dataclass(frozen=True)
class MapPolygon:
    id: str
    layer: str
    exterior: np.ndarray  # (n, 2)
    interiors: tuple[np.ndarray, ...] = ()


@dataclass(frozen=True)
class EgoInit:
    """Initial ego state at the rear axle; velocity and acceleration in the ego body frame."""

    x: float
    y: float
    heading: float
    vx: float = 0.0
    vy: float = 0.0
    ax: float = 0.0
    ay: float = 0.0
    time_us: int = 0
    tire_steering_angle: float = 0.0
    tire_steering_rate: float = 0.0
    angular_velocity: float = 0.0
    angular_acceleration: float = 0.0


@dataclass(frozen=True)
class Track:
    """A logged object: ``states`` is ``(51, 5)`` ``[x, y, heading, vx, vy]`` of the box centre, NaN rows
    where the object is not observed. ``sizes`` (optional, ``(51, 2)`` length and width per frame) is for
    boxes whose size changes over the frames (NAVSIM's metric cache interpolates logged boxes); without it
    every frame's box is ``length`` x ``width``."""

    token: str
    type: str
    length: float
    width: float
    height: float
    states: np.ndarray
    sizes: np.ndarray | None = None

    @property
    def is_agent(self) -> bool:
        from .constants import AGENT_TYPES

        return self.type in AGENT_TYPES


@dataclass(frozen=True)
class ScoringScene:
    token: str
    polygons: tuple[MapPolygon, ...]
    route_lane_ids: tuple[str, ...]
    centerline: np.ndarray  # (n, 3)
    ego: EgoInit
    tracks: tuple[Track, ...] = ()
    reference_trajectory: np.ndarray | None = None  # (41, >=3) world frame rear axle
    reference_time_us: np.ndarray | None = None  # (n,) int64 times of its states; None: t0 + k * 0.1 s
    agent_trajectory: np.ndarray | None = None  # (n, 3) ego frame
    agent_interval_s: float = 0.5
    expert_trajectory: np.ndarray | None = None  # (n, 3) ego frame, logged human driver
    expert_interval_s: float = 0.5
    speed_limit_mps: float | None = None
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __reduce__(self):
        # pickled packed (a few flat arrays instead of one small array per polygon and track): sending
        # scenes to worker processes costs ~10x less than pickling the dataclass tree
        return _unpack_scene, (_pack_scene(self),)

    def to_dict(self) -> dict[str, Any]:
        """Inverse of :func:`scene_from_dict` (the ``navsim-ref-scene/1`` JSON object)."""
        e = self.ego
        out: dict[str, Any] = {
            "format": SCENE_FORMAT,
            "id": self.token,
            "meta": dict(self.meta),
            "map": {
                "polygons": [
                    {"id": p.id, "layer": p.layer, "exterior": p.exterior.tolist(),
                     **({"interiors": [r.tolist() for r in p.interiors]} if p.interiors else {})}
                    for p in self.polygons
                ]
            },
            "route_lane_ids": list(self.route_lane_ids),
            "centerline": self.centerline.tolist(),
            "ego": {
                "x": e.x, "y": e.y, "heading": e.heading, "vx": e.vx, "vy": e.vy, "ax": e.ax, "ay": e.ay,
                "time_us": e.time_us, "tire_steering_angle": e.tire_steering_angle,
                "tire_steering_rate": e.tire_steering_rate, "angular_velocity": e.angular_velocity,
                "angular_acceleration": e.angular_acceleration,
            },
            "tracks": [
                {"track_token": t.token, "type": t.type, "length": t.length, "width": t.width,
                 "height": t.height,
                 "states": [None if not np.isfinite(s).all() else s.tolist() for s in t.states],
                 **({"sizes": [None if not np.isfinite(z).all() else z.tolist() for z in t.sizes]}
                    if t.sizes is not None else {})}
                for t in self.tracks
            ],
        }
        if self.reference_trajectory is not None:
            out["reference_trajectory"] = self.reference_trajectory.tolist()
        if self.reference_trajectory is not None and self.reference_time_us is not None:
            out["reference_time_us"] = [int(t) for t in self.reference_time_us]
        if self.agent_trajectory is not None:
            out["agent_trajectory"] = self.agent_trajectory.tolist()
            out["agent_interval_s"] = self.agent_interval_s
        if self.expert_trajectory is not None:
            out["expert_trajectory"] = self.expert_trajectory.tolist()
            out["expert_interval_s"] = self.expert_interval_s
        if self.speed_limit_mps is not None:
            out["speed_limit_mps"] = self.speed_limit_mps
        return out


def _num(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneFormatError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise SceneFormatError(f"{where}: expected a finite number, got {value!r}")
    return v


def _array(value: Any, where: str, cols: int, rows: int | None = None, min_rows: int = 1,
           more_cols: bool = False) -> np.ndarray:
    """A finite float array of shape ``(rows, cols)`` (``cols`` or more with ``more_cols``)."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise SceneFormatError(f"{where}: expected a numeric array") from None
    if arr.ndim != 2 or arr.shape[1] < cols or (arr.shape[1] != cols and not more_cols):
        raise SceneFormatError(f"{where}: expected rows of {cols}{'+' if more_cols else ''} numbers, got shape {arr.shape}")
    if rows is not None and arr.shape[0] != rows:
        raise SceneFormatError(f"{where}: expected {rows} rows, got {arr.shape[0]}")
    if arr.shape[0] < min_rows:
        raise SceneFormatError(f"{where}: expected at least {min_rows} rows, got {arr.shape[0]}")
    bad = np.argwhere(~np.isfinite(arr))
    if len(bad):
        raise SceneFormatError(f"{where}: non-finite value at row {bad[0][0]}, column {bad[0][1]}")
    return arr


def _track(d: Any, where: str) -> Track:
    if not isinstance(d, Mapping):
        raise SceneFormatError(f"{where}: expected an object")
    token = d.get("track_token")
    if not isinstance(token, str) or not token:
        raise SceneFormatError(f"{where}.track_token: expected a non-empty string")
    where = f"{where} ({token})"
    typ = d.get("type")
    if typ not in OBJECT_TYPES:
        raise SceneFormatError(f"{where}.type: {typ!r} is not one of {sorted(OBJECT_TYPES)}")
    length = _num(d.get("length"), f"{where}.length")
    width = _num(d.get("width"), f"{where}.width")
    if length <= 0 or width <= 0:
        raise SceneFormatError(f"{where}: length and width must be positive, got {length}, {width}")
    height = _num(d.get("height", 1.0), f"{where}.height")
    states_in = d.get("states")
    if not isinstance(states_in, list) or len(states_in) != NUM_OBSERVATION_FRAMES:
        n = len(states_in) if isinstance(states_in, list) else type(states_in).__name__
        raise SceneFormatError(f"{where}.states: expected {NUM_OBSERVATION_FRAMES} entries (0..5 s at 10 Hz), got {n}")
    states = np.full((NUM_OBSERVATION_FRAMES, 5), np.nan)
    for i, s in enumerate(states_in):
        if s is None:
            continue
        states[i] = _array([s], f"{where}.states[{i}]", 5, rows=1)[0]
    if not np.isfinite(states).all(axis=1).any():
        raise SceneFormatError(f"{where}.states: the object is never observed")
    sizes = None
    if d.get("sizes") is not None:
        sizes_in = d["sizes"]
        if not isinstance(sizes_in, list) or len(sizes_in) != NUM_OBSERVATION_FRAMES:
            raise SceneFormatError(f"{where}.sizes: expected {NUM_OBSERVATION_FRAMES} entries (length, width or null)")
        sizes = np.full((NUM_OBSERVATION_FRAMES, 2), np.nan)
        for i, z in enumerate(sizes_in):
            if z is not None:
                sizes[i] = _array([z], f"{where}.sizes[{i}]", 2, rows=1)[0]
        observed = np.isfinite(states).all(axis=1)
        if not np.isfinite(sizes[observed]).all() or (sizes[observed] <= 0).any():
            raise SceneFormatError(f"{where}.sizes: every observed frame needs a positive length and width")
    return Track(token, typ, length, width, height, states, sizes)


def _reference_times(value: Any, reference: np.ndarray | None, where: str) -> np.ndarray:
    """``reference_time_us``: one increasing integer microsecond time per reference state."""
    if reference is None:
        raise SceneFormatError(f"{where}: given without a reference_trajectory")
    if not isinstance(value, list) or len(value) != len(reference):
        n = len(value) if isinstance(value, list) else type(value).__name__
        raise SceneFormatError(f"{where}: expected a list of {len(reference)} integer times (one per "
                               f"reference_trajectory state), got {n}")
    for i, t in enumerate(value):
        if isinstance(t, bool) or not isinstance(t, int) or not -2**63 <= t < 2**63:
            raise SceneFormatError(f"{where}[{i}]: expected an integer time in microseconds, got {t!r}")
        if i and t <= value[i - 1]:
            raise SceneFormatError(f"{where}[{i}]: times must increase, got {t} after {value[i - 1]}")
    return np.asarray(value, dtype=np.int64)


def scene_from_dict(d: Any, where: str = "scene") -> ScoringScene:
    """Parse and validate one ``navsim-ref-scene/1`` object; errors name ``where``, the token and field."""
    if not isinstance(d, Mapping):
        raise SceneFormatError(f"{where}: expected a JSON object, got {type(d).__name__}")
    fmt = d.get("format", SCENE_FORMAT)
    if fmt != SCENE_FORMAT:
        raise SceneFormatError(f"{where}: unsupported scene format {fmt!r} (expected {SCENE_FORMAT!r})")
    token = d.get("id", d.get("token"))
    if not isinstance(token, str) or not token:
        raise SceneFormatError(f"{where}.id: expected a non-empty scene token")
    where = f"{where} ({token})"
    m = d.get("map")
    if not isinstance(m, Mapping) or not isinstance(m.get("polygons"), list):
        raise SceneFormatError(f"{where}.map.polygons: expected a list")
    polygons = []
    for i, p in enumerate(m["polygons"]):
        pw = f"{where}.map.polygons[{i}]"
        if not isinstance(p, Mapping) or not isinstance(p.get("id"), str):
            raise SceneFormatError(f"{pw}: expected an object with a string id")
        pw = f"{pw} ({p['id']})"
        if p.get("layer") not in LAYERS:
            raise SceneFormatError(f"{pw}.layer: {p.get('layer')!r} is not one of {list(LAYERS)}")
        ext = _array(p.get("exterior"), f"{pw}.exterior", 2, min_rows=3)
        ints = tuple(_array(r, f"{pw}.interiors[{j}]", 2, min_rows=3) for j, r in enumerate(p.get("interiors") or []))
        polygons.append(MapPolygon(p["id"], p["layer"], ext, ints))
    route = d.get("route_lane_ids", [])
    if not isinstance(route, list) or not all(isinstance(r, str) for r in route):
        raise SceneFormatError(f"{where}.route_lane_ids: expected a list of strings")
    centerline = _array(d.get("centerline"), f"{where}.centerline", 3, min_rows=2)
    e = d.get("ego")
    if not isinstance(e, Mapping):
        raise SceneFormatError(f"{where}.ego: expected an object")
    fields = {}
    for k in ("x", "y", "heading"):
        fields[k] = _num(e.get(k), f"{where}.ego.{k}")
    for k in ("vx", "vy", "ax", "ay", "tire_steering_angle", "tire_steering_rate", "angular_velocity",
              "angular_acceleration"):
        fields[k] = _num(e.get(k, 0.0), f"{where}.ego.{k}")
    t_us = e.get("time_us", 0)
    if isinstance(t_us, bool) or not isinstance(t_us, int) or t_us < 0:
        raise SceneFormatError(f"{where}.ego.time_us: expected a non-negative integer, got {t_us!r}")
    ego = EgoInit(time_us=t_us, **fields)
    tracks_in = d.get("tracks", [])
    if not isinstance(tracks_in, list):
        raise SceneFormatError(f"{where}.tracks: expected a list")
    tracks = tuple(_track(t, f"{where}.tracks[{i}]") for i, t in enumerate(tracks_in))
    seen: set[str] = set()
    for t in tracks:
        if t.token in seen:
            raise SceneFormatError(f"{where}.tracks: duplicate track_token {t.token!r}")
        seen.add(t.token)
    ref = d.get("reference_trajectory")
    ref_t = d.get("reference_time_us")
    ref_arr = None if ref is None else _array(ref, f"{where}.reference_trajectory", 3, more_cols=True,
                                              min_rows=NUM_STATES if ref_t is None else 2)
    if ref_t is not None:
        ref_t = _reference_times(ref_t, ref_arr, f"{where}.reference_time_us")
    agent = d.get("agent_trajectory")
    agent_arr = None if agent is None else _array(agent, f"{where}.agent_trajectory", 3)
    interval = _num(d.get("agent_interval_s", 0.5), f"{where}.agent_interval_s")
    expert = d.get("expert_trajectory")
    expert_arr = None if expert is None else _array(expert, f"{where}.expert_trajectory", 3)
    expert_interval = _num(d.get("expert_interval_s", 0.5), f"{where}.expert_interval_s")
    if interval <= 0 or expert_interval <= 0:
        raise SceneFormatError(f"{where}: trajectory intervals must be positive")
    speed = d.get("speed_limit_mps")
    speed_v = None if speed is None else _num(speed, f"{where}.speed_limit_mps")
    meta = d.get("meta") or {}
    return ScoringScene(
        token=token, polygons=tuple(polygons), route_lane_ids=tuple(route), centerline=centerline, ego=ego,
        tracks=tracks, reference_trajectory=ref_arr, reference_time_us=ref_t, agent_trajectory=agent_arr,
        agent_interval_s=interval,
        expert_trajectory=expert_arr, expert_interval_s=expert_interval, speed_limit_mps=speed_v, meta=dict(meta) if isinstance(meta, Mapping) else {},
    )


def _pack_scene(s: ScoringScene) -> tuple:
    rings = [r for p in s.polygons for r in (p.exterior, *p.interiors)]
    coords = np.concatenate(rings) if rings else np.zeros((0, 2))
    ring_len = np.array([len(r) for r in rings], dtype=np.int64)
    poly_rings = np.array([1 + len(p.interiors) for p in s.polygons], dtype=np.int64)
    polys = ([p.id for p in s.polygons], [p.layer for p in s.polygons], coords, ring_len, poly_rings)
    t = s.tracks
    tracks = ([x.token for x in t], [x.type for x in t], np.array([(x.length, x.width, x.height) for x in t]),
              np.stack([x.states for x in t]) if t else np.zeros((0, NUM_OBSERVATION_FRAMES, 5)),
              {i: x.sizes for i, x in enumerate(t) if x.sizes is not None})
    rest = {k: getattr(s, k) for k in ("token", "route_lane_ids", "centerline", "ego", "reference_trajectory",
                                       "reference_time_us", "agent_trajectory", "agent_interval_s",
                                       "expert_trajectory", "expert_interval_s", "speed_limit_mps", "meta")}
    return polys, tracks, rest


def _unpack_scene(packed: tuple) -> ScoringScene:
    (ids, layers, coords, ring_len, poly_rings), (tokens, types, dims, states, sizes), rest = packed
    rings = np.split(coords, np.cumsum(ring_len)[:-1]) if len(ring_len) else []
    polygons, k = [], 0
    for pid, layer, n in zip(ids, layers, poly_rings.tolist()):
        polygons.append(MapPolygon(pid, layer, rings[k], tuple(rings[k + 1:k + n])))
        k += n
    tracks = tuple(Track(tok, typ, float(d[0]), float(d[1]), float(d[2]), st, sizes.get(i))
                   for i, (tok, typ, d, st) in enumerate(zip(tokens, types, dims, states)))
    return ScoringScene(polygons=tuple(polygons), tracks=tracks, **rest)
