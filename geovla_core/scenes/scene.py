"""The planning scene: everything one NAVSIM-shaped sample holds, and its JSON record.

Frames: ``ego_pose`` is the world (map-frame) rear-axle pose at the scene time ``t = 0``; ``history``
and ``expert`` are in the ego rear-axle frame of that pose (NAVSIM); agents' tracks and the route are
in the world frame, because the scorer works there. See :mod:`geovla_core.scenes.frames` for the
rear-axle / box-centre convention.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from collections.abc import Mapping
from typing import Any

import numpy as np

from geovla_core.errors import ValidationError
from geovla_core.types import (
    NAVSIM_FUTURE_INTERVAL_S,
    NAVSIM_FUTURE_POSES,
    NAVSIM_HISTORY_POSES,
    Command,
    EgoState,
    PlanningInput,
    Trajectory,
)

from .frames import ego_to_world_poses, rotate_vectors, world_to_ego_poses

__all__ = ["MapRef", "AgentTracks", "Route", "Scene", "TRACK_FRAMES", "TRACK_INTERVAL_S", "SCENE_KINDS",
           "PAST_FRAMES", "PAST_INTERVAL_S"]

TRACK_FRAMES = 51  # 0 .. 5 s at 10 Hz, what NAVSIM's TTC needs
TRACK_INTERVAL_S = 0.1
PAST_FRAMES = 4  # the history times: 0, -0.5, -1.0, -1.5 s (NAVSIM's 2 Hz history frames)
PAST_INTERVAL_S = 0.5
SCENE_KINDS = ("logged", "generated")
BUNDLED_PREFIX = "bundled:"


def bundled_maps_dir() -> Path:
    """The sample maps shipped with geovla-core (package data)."""
    return Path(__file__).resolve().parent.parent / "data" / "maps"


@dataclass(frozen=True)
class MapRef:
    """Where a scene's map comes from. ``path`` is ``bundled:<sub/path>`` for the package's sample maps
    (portable across installs) or a filesystem path; ``name`` is the RoadMap's name."""

    path: str
    name: str

    @classmethod
    def for_file(cls, path: str | Path, name: str) -> "MapRef":
        p = Path(path).resolve()
        root = bundled_maps_dir()
        try:
            return cls(BUNDLED_PREFIX + p.relative_to(root).as_posix(), name)
        except ValueError:
            return cls(str(p), name)

    def resolve(self) -> Path:
        if self.path.startswith(BUNDLED_PREFIX):
            return bundled_maps_dir() / self.path[len(BUNDLED_PREFIX):]
        return Path(self.path)

    def load(self):
        """The :class:`~geovla_core.maps.RoadMap` (cached per process; see :func:`load_map_cached`)."""
        return load_map_cached(str(self.resolve()))


_MAP_CACHE: dict[str, Any] = {}


def load_map_cached(path: str):
    """``geovla_core.maps.load_map`` with a per-process cache keyed by the resolved path."""
    key = str(Path(path).resolve())
    if key not in _MAP_CACHE:
        from geovla_core.maps import load_map

        _MAP_CACHE[key] = load_map(key)
    return _MAP_CACHE[key]


def _arr(value: Any, shape: tuple, what: str, dtype=np.float64) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError):
        raise ValidationError(f"{what}: not numeric") from None
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise ValidationError(f"{what}: expected shape {want}, got {a.shape}")
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        raise ValidationError(f"{what}: non-finite values")
    return a


def _stored(a: np.ndarray, decimals: int, exact: bool) -> list:
    """``a`` as nested lists of floats for JSON: as they are (``json`` writes a float's shortest repr, which
    reads back to the same float) or rounded to ``decimals``."""
    a = np.asarray(a, dtype=np.float64)
    return (a if exact else a.round(decimals)).tolist()


@dataclass(frozen=True)
class AgentTracks:
    """Other agents over ``frames`` steps of ``interval_s`` from the scene time (frame 0 = now).

    ``poses`` (T, N, 3): box-centre x, y, heading in the world frame; ``velocity`` (T, N, 2) world
    m/s; ``valid`` (T, N) whether the agent is observed at that frame (invalid entries hold the
    nearest valid state, so arrays stay finite); ``sizes`` (N, 2) length, width; ``types`` lower-case.
    """

    ids: tuple[str, ...]
    types: tuple[str, ...]
    sizes: np.ndarray
    poses: np.ndarray
    velocity: np.ndarray
    valid: np.ndarray
    interval_s: float = TRACK_INTERVAL_S

    def __post_init__(self) -> None:
        object.__setattr__(self, "ids", tuple(str(i) for i in self.ids))
        object.__setattr__(self, "types", tuple(str(t).lower() for t in self.types))
        n = len(self.ids)
        if len(self.types) != n:
            raise ValidationError(f"AgentTracks: {n} ids but {len(self.types)} types")
        object.__setattr__(self, "sizes", _arr(self.sizes, (n, 2), "AgentTracks.sizes"))
        poses = _arr(np.asarray(self.poses, dtype=np.float64).reshape(-1, n, 3) if n else
                     np.zeros((len(np.asarray(self.valid)), 0, 3)), (None, n, 3), "AgentTracks.poses")
        t = poses.shape[0]
        object.__setattr__(self, "poses", poses)
        object.__setattr__(self, "velocity", _arr(np.asarray(self.velocity, dtype=np.float64).reshape(t, n, 2),
                                                  (t, n, 2), "AgentTracks.velocity"))
        object.__setattr__(self, "valid", _arr(np.asarray(self.valid).reshape(t, n), (t, n), "AgentTracks.valid", bool))

    @classmethod
    def empty(cls, frames: int = TRACK_FRAMES) -> "AgentTracks":
        return cls((), (), np.zeros((0, 2)), np.zeros((frames, 0, 3)), np.zeros((frames, 0, 2)),
                   np.zeros((frames, 0), bool))

    @property
    def num_agents(self) -> int:
        return len(self.ids)

    @property
    def num_frames(self) -> int:
        return int(self.poses.shape[0])

    def in_ego_frame(self, ego_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Poses (T, N, 3) and velocities (T, N, 2) in the ego frame of ``ego_pose``."""
        return world_to_ego_poses(self.poses, ego_pose), rotate_vectors(self.velocity, -float(ego_pose[2]))

    def to_dict(self, exact: bool = False) -> dict[str, Any]:
        """JSON form; ``exact`` keeps every float as it is, else sizes and velocities to 1 mm(/s) and poses to
        0.1 mm / 1e-4 rad (see :meth:`Scene.to_record`)."""
        return {
            "ids": list(self.ids), "types": list(self.types), "sizes": _stored(self.sizes, 3, exact),
            "poses": _stored(self.poses, 4, exact), "velocity": _stored(self.velocity, 3, exact),
            "valid": self.valid.astype(int).tolist(), "interval_s": self.interval_s,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "AgentTracks":
        n = len(d["ids"])
        t = len(d["valid"])
        return cls(d["ids"], d["types"], np.asarray(d["sizes"], float).reshape(n, 2),
                   np.asarray(d["poses"], float).reshape(t, n, 3), np.asarray(d["velocity"], float).reshape(t, n, 2),
                   np.asarray(d["valid"], bool).reshape(t, n), float(d.get("interval_s", TRACK_INTERVAL_S)))


@dataclass(frozen=True)
class Route:
    """The route the ego follows: lane ids in driving order and the route centerline (M, 2), world frame.

    The centerline is the path the expert drives (lane changes included), extended past the end of the
    expert future so that NAVSIM's 20 m look-ahead and the scorer's progress both have a line to use."""

    lane_ids: tuple[str, ...]
    centerline: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "lane_ids", tuple(str(i) for i in self.lane_ids))
        c = _arr(self.centerline, (None, 2), "Route.centerline")
        if len(c) < 2:
            raise ValidationError("Route.centerline needs at least 2 points")
        object.__setattr__(self, "centerline", c)

    def to_dict(self, exact: bool = False) -> dict[str, Any]:
        """JSON form; ``exact`` keeps the centreline as it is, else to 1 mm."""
        return {"lane_ids": list(self.lane_ids), "centerline": _stored(self.centerline, 3, exact)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Route":
        return cls(d["lane_ids"], d["centerline"])


@dataclass(frozen=True)
class Scene:
    """One planning sample. ``image`` may be None until rendered or loaded.

    ``past_agents`` (optional; older datasets lack it) holds the other agents at the history times, going
    BACKWARDS: its frame ``k`` is ``k * interval_s`` before the scene time (frame 0 = now, default frames at
    0, -0.5, -1.0, -1.5 s), world box-centre poses like ``agents``; with the ego's history it is what an
    earlier camera frame (DynVLA's t - 1 s) needs. :meth:`ego_pose_at` and :meth:`agents_at` give the ego
    pose and the agent boxes at any stored time, past or future.

    ``scenario`` says what the expert does (``straight``, ``left_turn``, ``right_turn``,
    ``lane_change_left``, ``lane_change_right``, ``merge``, ``follow`` ...); ``kind`` is ``logged``
    (real recorded traffic) or ``generated`` (IDM traffic on a sampled route).
    """

    token: str
    kind: str
    map_ref: MapRef
    ego_pose: np.ndarray
    history: np.ndarray
    ego_state: EgoState
    command: Command
    expert: Trajectory
    agents: AgentTracks
    route: Route | None
    scenario: str = "unknown"
    image: np.ndarray | None = None
    split: str = "train"
    meta: dict[str, Any] = field(default_factory=dict)
    past_agents: AgentTracks | None = None

    def __post_init__(self) -> None:
        if self.kind not in SCENE_KINDS:
            raise ValidationError(f"Scene.kind must be one of {SCENE_KINDS}, got {self.kind!r}")
        if self.past_agents is not None and not isinstance(self.past_agents, AgentTracks):
            raise ValidationError(f"Scene.past_agents must be AgentTracks or None, got {type(self.past_agents).__name__}")
        object.__setattr__(self, "ego_pose", _arr(self.ego_pose, (3,), "Scene.ego_pose"))
        object.__setattr__(self, "history", _arr(self.history, (NAVSIM_HISTORY_POSES, 3), "Scene.history"))
        object.__setattr__(self, "command", Command.parse(self.command))
        if self.expert.num_poses != NAVSIM_FUTURE_POSES or abs(self.expert.interval_s - NAVSIM_FUTURE_INTERVAL_S) > 1e-9:
            raise ValidationError(f"Scene.expert must have {NAVSIM_FUTURE_POSES} poses at {NAVSIM_FUTURE_INTERVAL_S} s, "
                                  f"got {self.expert.num_poses} at {self.expert.interval_s} s")
        if self.image is not None:
            img = np.asarray(self.image)
            if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
                raise ValidationError(f"Scene.image must be (H, W, 3) uint8, got {img.shape} {img.dtype}")

    def planning_input(self) -> PlanningInput:
        """What the planner sees: image, history, ego state, command (NAVSIM's agent input)."""
        if self.image is None:
            raise ValidationError(f"scene {self.token}: no image (render it or load it from a dataset)")
        return PlanningInput(self.image, self.history, self.ego_state, self.command, token=self.token)

    def with_image(self, image: np.ndarray) -> "Scene":
        return replace(self, image=image)

    def expert_world(self) -> np.ndarray:
        """The expert future as world rear-axle poses (8, 3)."""
        return ego_to_world_poses(self.expert.poses, self.ego_pose)

    def history_world(self) -> np.ndarray:
        return ego_to_world_poses(self.history, self.ego_pose)

    def load_map(self):
        """The scene's RoadMap (cached per process)."""
        return self.map_ref.load()

    def ego_pose_at(self, seconds: float) -> np.ndarray:
        """World rear-axle pose ``seconds`` from the scene time: a history pose (``<= 0``) or an expert pose
        (``> 0``), on their 0.5 s grids."""
        s = float(seconds)
        if s <= 1e-9:
            k = len(self.history) - 1 + int(round(s / PAST_INTERVAL_S))
            if not (0 <= k < len(self.history)) or abs((k - len(self.history) + 1) * PAST_INTERVAL_S - s) > 1e-6:
                raise ValidationError(f"scene {self.token}: no history pose at {s:+g} s")
            return ego_to_world_poses(self.history[k][None], self.ego_pose)[0]
        k = int(round(s / self.expert.interval_s)) - 1
        if not (0 <= k < self.expert.num_poses) or abs((k + 1) * self.expert.interval_s - s) > 1e-6:
            raise ValidationError(f"scene {self.token}: no expert pose at {s:+g} s")
        return ego_to_world_poses(self.expert.poses[k][None], self.ego_pose)[0]

    def agents_at(self, seconds: float) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
        """The agents observed ``seconds`` from the scene time: world box-centre poses ``(M, 3)``, sizes
        ``(M, 2)`` and types. Future times (``>= 0``) come from ``agents``, past ones from ``past_agents``."""
        s = float(seconds)
        tracks = self.agents if s >= -1e-9 else self.past_agents
        if tracks is None:
            raise ValidationError(f"scene {self.token}: no past agent states (a dataset built before they were "
                                  f"stored); rebuild the scenes to render {s:+g} s")
        k = int(round(abs(s) / tracks.interval_s))
        if abs(k * tracks.interval_s - abs(s)) > 1e-6 or k >= tracks.num_frames:
            raise ValidationError(f"scene {self.token}: no agent frame at {s:+g} s "
                                  f"({tracks.num_frames} frames of {tracks.interval_s} s)")
        ok = tracks.valid[k] if tracks.num_agents else np.zeros(0, bool)
        return tracks.poses[k, ok], tracks.sizes[ok], tuple(t for t, v in zip(tracks.types, ok) if v)

    def to_record(self, image_path: str | None, *, exact: bool = False) -> dict[str, Any]:
        """The JSON record of the dataset's ``scenes.jsonl`` (see :mod:`geovla_core.scenes.dataset`).

        ``exact`` writes every float at full precision, so the record reads back to the very same scene (what
        scenes from a recorded dataset need, e.g. NAVSIM's, to score as their source scores them). Otherwise
        poses are kept to 0.1 mm / 1e-4 rad and velocities, sizes and the route to 1 mm: smaller, and a seeded
        build writes the same bytes even where another CPU's libm differs in the last bits.
        """
        exact = bool(exact)
        return {
            "token": self.token, "kind": self.kind, "scenario": self.scenario, "split": self.split,
            "map": {"path": self.map_ref.path, "name": self.map_ref.name},
            "ego_pose": _stored(self.ego_pose, 4, exact),
            "history": _stored(self.history, 4, exact),
            "ego_state": {"velocity": _stored(np.asarray(self.ego_state.velocity, np.float64), 4, exact),
                          "acceleration": _stored(np.asarray(self.ego_state.acceleration, np.float64), 4, exact)},
            "command": self.command.name.lower(),
            "expert": {"poses": _stored(self.expert.poses, 4, exact), "interval_length": self.expert.interval_s},
            "agents": self.agents.to_dict(exact),
            "route": None if self.route is None else self.route.to_dict(exact),
            "image": image_path,
            "image_shape": None if self.image is None else list(np.asarray(self.image).shape),
            "meta": self.meta,
            **({} if self.past_agents is None else {"past_agents": self.past_agents.to_dict(exact)}),
        }
