"""NAVSIM v1.1 agent inputs and outputs <-> geovla types, without importing navsim.

NAVSIM's ``AgentInput`` (``navsim.common.dataclasses``) holds, per history frame (4 at 2 Hz, the current last):
``ego_statuses[i]`` with ``ego_pose`` (x, y, heading; in the current rear-axle frame unless ``in_global_frame``),
``ego_velocity`` / ``ego_acceleration`` (2 each, ego body frame) and ``driving_command`` (one-hot of 4: left,
straight, right, unknown), and ``cameras[i].cam_f0.image`` (``np.array`` of the JPEG: uint8 RGB, ``None`` for a
frame the ``SensorConfig`` did not load). geovla's :class:`~geovla_core.PlanningInput` has the same frames and
units, so the conversion is a re-packing plus checks; these functions duck-type the NAVSIM objects and are
tested without navsim.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from geovla_core import CURRENT_FRAME, Command, EgoState, PlanningInput, Trajectory, ValidationError, check_input_frames

CAMERAS = ("cam_f0", "cam_l0", "cam_l1", "cam_l2", "cam_r0", "cam_r1", "cam_r2", "cam_b0")
NAVSIM_HISTORY_FRAMES = 4  # SceneFilter.num_history_frames default: 1.5 s of history + the current frame
NAVSIM_FRAME_INTERVAL_S = 0.5  # AgentInput's history frames are 2 Hz


def camera_frame_indices(frames: Sequence[float] = CURRENT_FRAME, num_frames: int = NAVSIM_HISTORY_FRAMES) -> tuple[int, ...]:
    """A planner's ``input_frames`` (seconds from t) -> AgentInput history indices (the current frame is
    ``num_frames - 1``; DynVLA's ``(-1.0, 0.0)`` -> ``(1, 3)``); a time off the 2 Hz grid or before the
    first history frame is a one-line error."""
    out = []
    for t in check_input_frames(frames):
        k = num_frames - 1 + int(round(t / NAVSIM_FRAME_INTERVAL_S))
        if k < 0 or abs((k - num_frames + 1) * NAVSIM_FRAME_INTERVAL_S - t) > 1e-6:
            raise ValidationError(f"the planner reads the front image at {t:+g} s, which is not one of NAVSIM's "
                                  f"{num_frames} history frames at {NAVSIM_FRAME_INTERVAL_S:g} s")
        out.append(k)
    return tuple(out)


def command_from_one_hot(value: Any, where: str = "driving_command") -> Command:
    """NAVSIM's 4-vector (left, straight, right, unknown) -> :class:`Command`; all zeros -> UNKNOWN."""
    v = np.asarray(value, dtype=np.float64).reshape(-1)
    if v.shape != (4,) or not np.all(np.isfinite(v)):
        raise ValidationError(f"{where}: expected a one-hot vector of 4 (left, straight, right, unknown), got {value!r}")
    if not np.any(v):
        return Command.UNKNOWN
    if np.count_nonzero(v) != 1 or v.max() != 1.0:
        raise ValidationError(f"{where}: expected exactly one entry set to 1, got {v.tolist()}")
    return Command(int(np.argmax(v)))


def command_one_hot(command: Command | int | str) -> np.ndarray:
    """:class:`Command` -> NAVSIM's int one-hot of 4 (as the OpenScene logs store ``driving_command``)."""
    return Command.parse(command).one_hot().astype(np.int64)


def relative_poses(origin: Sequence[float], poses: np.ndarray) -> np.ndarray:
    """World-frame ``(n, 3)`` poses in the frame of ``origin`` (x forward, y left), headings wrapped to
    [-pi, pi): what NAVSIM's ``convert_absolute_to_relative_se2_array`` computes."""
    poses = np.asarray(poses, dtype=np.float64)
    x0, y0, h0 = (float(v) for v in origin)
    c, s = np.cos(h0), np.sin(h0)
    dx, dy = poses[:, 0] - x0, poses[:, 1] - y0
    heading = (poses[:, 2] - h0 + np.pi) % (2 * np.pi) - np.pi
    return np.stack([c * dx + s * dy, -s * dx + c * dy, heading], axis=1)


def absolute_poses(origin: Sequence[float], poses: np.ndarray) -> np.ndarray:
    """Inverse of :func:`relative_poses`: ego-frame poses back to the world frame of ``origin``."""
    poses = np.asarray(poses, dtype=np.float64)
    x0, y0, h0 = (float(v) for v in origin)
    c, s = np.cos(h0), np.sin(h0)
    heading = (poses[:, 2] + h0 + np.pi) % (2 * np.pi) - np.pi
    return np.stack([x0 + c * poses[:, 0] - s * poses[:, 1], y0 + s * poses[:, 0] + c * poses[:, 1], heading], axis=1)


def _image(cameras: Any, name: str, frame: int) -> np.ndarray:
    cam = getattr(cameras, name, None)
    img = getattr(cam, "image", None)
    if img is None:
        raise ValidationError(
            f"AgentInput.cameras[{frame}].{name}.image is empty: the agent's get_sensor_config() must load "
            f"{name.upper()} for history frame {frame}")
    img = np.asarray(img)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValidationError(f"AgentInput.cameras[{frame}].{name}.image: expected (H, W, 3) RGB, got {img.shape}")
    if img.dtype != np.uint8:  # NAVSIM loads JPEGs as uint8; accept float images in [0, 1] or [0, 255]
        f = img.astype(np.float64)
        f = f * 255.0 if f.max(initial=0.0) <= 1.0 else f
        img = np.clip(np.rint(f), 0, 255).astype(np.uint8)
    return img


def agent_input_to_planning_input(agent_input: Any, token: str | None = None, camera: str = "cam_f0",
                                  frames: Sequence[float] = CURRENT_FRAME) -> PlanningInput:
    """A NAVSIM ``AgentInput`` -> :class:`~geovla_core.PlanningInput` for the current (last) frame:
    image = the current ``camera`` frame, history = every status's pose in the current rear-axle frame
    (oldest first, the current pose at the origin), ego state and command = the current status's. With
    earlier ``frames`` (a planner's ``input_frames``, e.g. DynVLA's ``(-1.0, 0.0)``) their recorded ``camera``
    images become ``past_images`` (the sensor config must load them: :func:`camera_frame_indices`)."""
    statuses = list(getattr(agent_input, "ego_statuses", None) or [])
    if not statuses:
        raise ValidationError("AgentInput.ego_statuses is empty")
    poses = []
    for i, st in enumerate(statuses):
        p = np.asarray(getattr(st, "ego_pose", None), dtype=np.float64).reshape(-1)
        if p.shape != (3,):
            raise ValidationError(f"AgentInput.ego_statuses[{i}].ego_pose: expected (x, y, heading), got {p.shape}")
        poses.append(p)
    history = np.stack(poses)
    if any(bool(getattr(st, "in_global_frame", False)) for st in statuses):
        history = relative_poses(history[-1], history)
    current = statuses[-1]
    vel = np.asarray(current.ego_velocity, dtype=np.float64).reshape(-1)
    acc = np.asarray(current.ego_acceleration, dtype=np.float64).reshape(-1)
    ego = EgoState(velocity=tuple(vel[:2]), acceleration=tuple(acc[:2]))
    command = command_from_one_hot(current.driving_command, f"AgentInput.ego_statuses[{len(statuses) - 1}].driving_command")
    cameras = list(getattr(agent_input, "cameras", None) or [])
    if len(cameras) != len(statuses):
        raise ValidationError(f"AgentInput has {len(statuses)} ego statuses but {len(cameras)} camera frames")
    image = _image(cameras[-1], camera, len(cameras) - 1)
    frames = check_input_frames(frames)
    indices = camera_frame_indices(frames, len(cameras))
    past = tuple(_image(cameras[k], camera, k) for k in indices[:-1])
    return PlanningInput(image=image, history=history, ego_state=ego, command=command, token=token,
                         past_images=past, past_times_s=frames[:-1])


def resample_trajectory(traj: Trajectory, num_poses: int, interval_s: float) -> np.ndarray:
    """``(num_poses, 3)`` poses of ``traj`` at ``interval_s`` (linear in x, y and unwrapped heading, from the
    anchor at t = 0); the trajectory itself when its sampling already matches. Beyond the horizon is an error."""
    if traj.num_poses == num_poses and abs(traj.interval_s - interval_s) < 1e-9:
        return np.asarray(traj.poses, dtype=np.float64)
    want = interval_s * np.arange(1, num_poses + 1)
    if want[-1] > traj.horizon_s + 1e-9:
        raise ValidationError(f"the planner's trajectory covers {traj.horizon_s:g} s; NAVSIM asks for "
                              f"{num_poses} poses at {interval_s:g} s ({want[-1]:g} s)")
    full = traj.with_anchor()
    t = traj.interval_s * np.arange(len(full))
    heading = np.unwrap(full[:, 2])
    out = np.stack([np.interp(want, t, full[:, 0]), np.interp(want, t, full[:, 1]), np.interp(want, t, heading)], axis=1)
    out[:, 2] = (out[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return out


def sensor_config_fields(camera_frames: Sequence[int] = (NAVSIM_HISTORY_FRAMES - 1,), camera: str = "cam_f0") -> dict:
    """Keyword arguments of NAVSIM's ``SensorConfig``: ``camera`` at the given history frames (default the
    current one, the only frame a geovla planner reads), every other sensor off (loading costs time)."""
    if camera not in CAMERAS:
        raise ValidationError(f"unknown NAVSIM camera {camera!r}; known: {', '.join(CAMERAS)}")
    frames = sorted({int(f) for f in camera_frames})
    if not frames or frames[0] < 0:
        raise ValidationError(f"camera_frames must be non-negative history indices, got {list(camera_frames)}")
    fields: dict[str, Any] = {c: False for c in CAMERAS}
    fields["lidar_pc"] = False
    fields[camera] = frames
    return fields
