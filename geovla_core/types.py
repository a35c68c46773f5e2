"""The planner's inputs and outputs, validated at construction.

Frames and units follow NAVSIM: metres, seconds, radians; poses ``(x, y, heading)`` in the rear-axle
frame of the current ego pose (x forward, y left, heading counter-clockwise).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from .errors import TrajectoryError, ValidationError

NAVSIM_HISTORY_POSES = 4
NAVSIM_HISTORY_INTERVAL_S = 0.5
NAVSIM_FUTURE_POSES = 8
NAVSIM_FUTURE_INTERVAL_S = 0.5


class Command(enum.IntEnum):
    """High-level navigation command c_t, in NAVSIM's one-hot order (left, straight, right, unknown)."""

    LEFT = 0
    STRAIGHT = 1
    RIGHT = 2
    UNKNOWN = 3

    @classmethod
    def parse(cls, value: "Command | int | str") -> "Command":
        """Accept a Command, its index, or its name in any case (``"left"``, ``"TURN LEFT"``)."""
        if isinstance(value, Command):
            return value
        if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
            try:
                return cls(int(value))
            except ValueError:
                raise ValidationError(f"command index {value} is not one of 0..3 (left, straight, right, unknown)") from None
        if isinstance(value, str):
            key = value.strip().upper().replace("TURN ", "").replace("GO ", "")
            if key in cls.__members__:
                return cls[key]
        raise ValidationError(f"unknown command {value!r}; known: left, straight, right, unknown")

    def one_hot(self) -> np.ndarray:
        v = np.zeros(4, dtype=np.float32)
        v[int(self)] = 1.0
        return v


def _as_poses(value: Any, what: str, n: int | None = None) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TrajectoryError(f"{what}: not numeric ({exc})") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise TrajectoryError(f"{what}: expected shape (n, 3) of (x, y, heading), got {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise TrajectoryError(f"{what}: expected {n} poses, got {arr.shape[0]}")
    bad = ~np.isfinite(arr)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise TrajectoryError(f"{what}: non-finite value {arr[i, j]} at pose {i}, field {'xyh'[j]}")
    return arr


@dataclass(frozen=True)
class EgoState:
    """Ego state s_t in the ego frame: velocity (vx, vy) in m/s and acceleration (ax, ay) in m/s^2."""

    velocity: tuple[float, float] = (0.0, 0.0)
    acceleration: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("velocity", "acceleration"):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != 2 or not all(math.isfinite(x) for x in v):
                raise ValidationError(f"EgoState.{name} must be two finite numbers, got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)

    @property
    def speed(self) -> float:
        return math.hypot(*self.velocity)

    def as_array(self) -> np.ndarray:
        """``[vx, vy, ax, ay]`` as float32 (the 4 numbers of NAVSIM's ego status besides the command)."""
        return np.array([*self.velocity, *self.acceleration], dtype=np.float32)


@dataclass(frozen=True)
class Trajectory:
    """A planned or expert trajectory: ``n`` future poses after the anchor pose, ``interval_s`` apart.

    ``poses`` has shape ``(n, 3)``; the anchor (the current pose, the origin of the ego frame by
    default) is kept apart because NAVSIM's agents output only the future poses.
    """

    poses: np.ndarray
    interval_s: float = NAVSIM_FUTURE_INTERVAL_S
    anchor: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        object.__setattr__(self, "poses", _as_poses(self.poses, "Trajectory.poses"))
        if self.poses.shape[0] == 0:
            raise TrajectoryError("Trajectory.poses: a trajectory needs at least one future pose")
        anchor = _as_poses(np.asarray(self.anchor, dtype=np.float64).reshape(1, -1), "Trajectory.anchor", 1)[0]
        object.__setattr__(self, "anchor", anchor)
        try:
            interval = float(self.interval_s)
        except (TypeError, ValueError):
            raise TrajectoryError(f"Trajectory.interval_s must be a number, got {self.interval_s!r}") from None
        if not math.isfinite(interval) or interval <= 0:
            raise TrajectoryError(f"Trajectory.interval_s must be a positive finite number, got {self.interval_s!r}")
        object.__setattr__(self, "interval_s", interval)

    @property
    def num_poses(self) -> int:
        return int(self.poses.shape[0])

    @property
    def horizon_s(self) -> float:
        return self.num_poses * self.interval_s

    def with_anchor(self) -> np.ndarray:
        """``(n + 1, 3)``: the anchor followed by the future poses (the paper's Y_t)."""
        return np.vstack([self.anchor[None], self.poses])

    def to_dict(self) -> dict[str, Any]:
        """NAVSIM-style JSON: ``{"poses": [[x, y, heading], ...], "interval_length": 0.5}``."""
        return {"poses": self.poses.round(6).tolist(), "interval_length": self.interval_s}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "trajectory") -> "Trajectory":
        if not isinstance(data, Mapping) or "poses" not in data:
            raise TrajectoryError(f"{where}: expected an object with 'poses' (and optional 'interval_length')")
        interval = data.get("interval_length", data.get("interval_s", NAVSIM_FUTURE_INTERVAL_S))
        try:
            return cls(poses=data["poses"], interval_s=interval)
        except TrajectoryError as exc:
            raise TrajectoryError(f"{where}: {exc}") from None


@dataclass(frozen=True)
class InvalidPlan:
    """A planner's output for one sample that is not a plan (e.g. a diverged, non-finite decoder output).

    ``plan_batch`` returns one in that sample's place, the rest of the batch planned normally. The scorers
    count it as an invalid scene with ``reason`` (see :func:`geovla_core.scoring.as_trajectory`), as NAVSIM
    counts a failed agent; it is never turned into a made-up (e.g. pose-0) trajectory.
    """

    reason: str
    num_poses: int = NAVSIM_FUTURE_POSES
    interval_s: float = NAVSIM_FUTURE_INTERVAL_S

    def to_dict(self) -> dict[str, Any]:
        """The predictions-file entry: no poses, the reason kept (scored as invalid when read back)."""
        return {"poses": None, "interval_length": self.interval_s, "invalid": self.reason}


def plans_from_poses(poses: np.ndarray, interval_s: float,
                     reason: str = "the decoder's output is non-finite (diverged)") -> list["Trajectory | InvalidPlan"]:
    """``(B, n, 3)`` decoder output -> one :class:`Trajectory` per sample, an :class:`InvalidPlan` where a
    sample has a non-finite value (that sample only)."""
    arr = np.asarray(poses, dtype=np.float64)
    return [Trajectory(p, interval_s=interval_s) if np.isfinite(p).all()
            else InvalidPlan(reason, num_poses=int(p.shape[0]), interval_s=float(interval_s)) for p in arr]


#: the frames a planner reads when it declares nothing: the current front image only
CURRENT_FRAME: tuple[float, ...] = (0.0,)


def same_frame_time(a: float, b: float) -> bool:
    """Whether two frame times (seconds from t) name the same frame; times read from configs and JSON may
    differ from the ones written by float noise, far below a frame interval."""
    return abs(a - b) < 1e-6


def _check_image(value: Any, what: str) -> np.ndarray:
    img = np.asarray(value)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValidationError(f"{what} must be (H, W, 3) uint8 RGB, got {img.shape} {img.dtype}")
    return img


def check_input_frames(frames: Any, who: str = "planner") -> tuple[float, ...]:
    """A planner's ``input_frames`` validated: increasing times in seconds relative to t, the last one 0.0
    (the current image), the others negative (earlier front images, e.g. DynVLA's ``(-1.0, 0.0)``)."""
    try:
        out = tuple(float(t) for t in frames)
    except (TypeError, ValueError):
        raise ValidationError(f"{who}: input_frames must be a sequence of times in seconds, got {frames!r}") from None
    if not out or out[-1] != 0.0 or any(not math.isfinite(t) for t in out) \
            or any(b <= a for a, b in zip(out, out[1:])):
        raise ValidationError(f"{who}: input_frames must be increasing finite times ending with 0.0 (the current "
                              f"image), e.g. (-1.0, 0.0); got {frames!r}")
    return out


@dataclass(frozen=True)
class PlanningInput:
    """What a planner sees at time t: front image I_t, ego history H_t, ego state s_t, command c_t.

    ``image`` is ``(H, W, 3)`` uint8 RGB. ``history`` is ``(m, 3)`` past poses in the current ego frame,
    oldest first (NAVSIM: 4 poses at 2 Hz, the last one being the current pose at the origin).

    ``past_images`` (optional) are earlier front images of the same size, taken ``past_times_s`` seconds
    from t (negative, one time per image; DynVLA reads ``-1.0``). Only a planner declaring them in its
    ``input_frames`` reads them; the data pipelines supply them only to such a planner
    (:meth:`frame_images`).
    """

    image: np.ndarray
    history: np.ndarray
    ego_state: EgoState
    command: Command
    token: str | None = None
    past_images: tuple[np.ndarray, ...] = ()
    past_times_s: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        img = _check_image(self.image, "PlanningInput.image")
        object.__setattr__(self, "image", img)
        past = tuple(_check_image(p, f"PlanningInput.past_images[{i}]") for i, p in enumerate(self.past_images))
        try:
            times = tuple(float(t) for t in self.past_times_s)
        except (TypeError, ValueError):
            raise ValidationError(f"PlanningInput.past_times_s must be numbers, got {self.past_times_s!r}") from None
        if len(times) != len(past):
            raise ValidationError(f"PlanningInput.past_times_s has {len(times)} times for {len(past)} past_images")
        for i, (t, p) in enumerate(zip(times, past)):
            if not (math.isfinite(t) and t < 0) or times.count(t) > 1:
                raise ValidationError(f"PlanningInput.past_times_s[{i}] must be a distinct negative time in seconds, "
                                      f"got {t}")
            if p.shape != img.shape:
                raise ValidationError(f"PlanningInput.past_images[{i}] has shape {p.shape}, the image {img.shape}")
        object.__setattr__(self, "past_images", past)
        object.__setattr__(self, "past_times_s", times)
        try:
            hist = _as_poses(self.history, "PlanningInput.history")
        except TrajectoryError as exc:
            raise ValidationError(str(exc)) from None
        object.__setattr__(self, "history", hist)
        if not isinstance(self.ego_state, EgoState):
            raise ValidationError(f"PlanningInput.ego_state must be an EgoState, got {type(self.ego_state).__name__}")
        object.__setattr__(self, "command", Command.parse(self.command))

    def frame_images(self, frames: Sequence[float] = CURRENT_FRAME) -> list[np.ndarray]:
        """The images at ``frames`` (seconds from t; ``0.0`` is :attr:`image`), in that order; a frame this
        input does not carry is a one-line :class:`ValidationError` naming the field."""
        out = []
        for t in frames:
            t = float(t)
            if t == 0.0:
                out.append(self.image)
                continue
            hits = [p for s, p in zip(self.past_times_s, self.past_images) if same_frame_time(s, t)]
            if not hits:
                have = ", ".join(f"{s:+g} s" for s in self.past_times_s) or "none"
                raise ValidationError(f"PlanningInput{'' if self.token is None else f' {self.token}'}: field "
                                      f"'past_images' has no image at {t:+g} s (has: {have}); the planner reads "
                                      f"frames {tuple(float(f) for f in frames)}")
            out.append(hits[0])
        return out


def stack_inputs(inputs: Sequence[PlanningInput], frames: Sequence[float] = CURRENT_FRAME) -> dict[str, np.ndarray]:
    """Batch planning inputs into arrays: images (B,H,W,3) uint8, history (B,m,3), ego (B,4), command (B,).

    With more ``frames`` than the current one (a planner's ``input_frames``), also ``frames``:
    ``(B, T, H, W, 3)`` uint8, the images at those times in order (the current one last)."""
    if not inputs:
        raise ValidationError("cannot batch an empty list of planning inputs")
    shapes = {x.image.shape for x in inputs}
    if len(shapes) > 1:
        raise ValidationError(f"images in one batch must share a shape, got {sorted(shapes)}")
    extra = {} if tuple(float(t) for t in frames) == CURRENT_FRAME else \
        {"frames": np.stack([np.stack(x.frame_images(frames)) for x in inputs])}
    return {
        **extra,
        "images": np.stack([x.image for x in inputs]),
        "history": np.stack([x.history for x in inputs]).astype(np.float32),
        "ego_state": np.stack([x.ego_state.as_array() for x in inputs]),
        "command": np.array([int(x.command) for x in inputs], dtype=np.int64),
    }
