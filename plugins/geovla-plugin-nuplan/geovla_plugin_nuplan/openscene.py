"""OpenScene / NAVSIM logs: ``navsim_logs/<split>/<log>.pkl``, read through the core's allow-listed
unpickler, never ``pickle.load``.

A log is a pickled list of frame dicts at 2 Hz (token, timestamp, log_name, map_location, roadblock_ids,
ego2global_translation / _rotation, ego_dynamic_state, driving_command, anns, cams, ...). Only the
globals such a file holds are allowed: numpy's array / scalar / dtype reconstruction functions and the
builtin containers pickle protocol 2 spells as globals; any other class is refused with its name.

NAVSIM's scene semantics (``SceneFilter`` defaults of NAVSIM v1.1): a log is cut into windows of
``num_history_frames + num_future_frames`` = 4 + 10 frames, one every ``frame_interval`` frames (default:
the window length, so windows do not overlap); short windows are dropped, and so are windows whose
current frame (the last history frame) has no ``roadblock_ids`` (``has_route``). The scene token is the
current frame's token.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from geovla_core.errors import DatasetError
from geovla_core.io import BUILTIN_GLOBALS, NUMPY_GLOBALS, safe_load

__all__ = ["OPENSCENE_GLOBALS", "FRAME_KEYS", "NUM_HISTORY_FRAMES", "NUM_FUTURE_FRAMES", "read_log",
           "scene_windows", "frame_pose", "relative_poses", "log_files", "LogWindow"]

#: exactly what an OpenScene log pickle may name
OPENSCENE_GLOBALS = {**NUMPY_GLOBALS, **BUILTIN_GLOBALS}
NUM_HISTORY_FRAMES = 4
NUM_FUTURE_FRAMES = 10
FRAME_INTERVAL_S = 0.5

#: frame key -> what it must be (checked on read, so a bad log fails naming file, frame and field)
FRAME_KEYS: dict[str, str] = {
    "token": "str", "timestamp": "int", "log_name": "str", "map_location": "str", "roadblock_ids": "list",
    "ego2global_translation": "vector3", "ego2global_rotation": "vector4", "ego_dynamic_state": "vector4",
    "driving_command": "vector4", "anns": "dict", "cams": "dict",
}
ANN_KEYS = ("gt_boxes", "gt_names", "gt_velocity_3d", "track_tokens")


def _check_frame(frame: Any, where: str) -> None:
    if not isinstance(frame, dict):
        raise DatasetError(f"{where}: a frame must be a dict, got {type(frame).__name__}")
    for key, kind in FRAME_KEYS.items():
        if key not in frame:
            raise DatasetError(f"{where}: missing field '{key}'")
        v = frame[key]
        if kind == "str" and not isinstance(v, str):
            raise DatasetError(f"{where}: field '{key}' must be a string, got {type(v).__name__}")
        if kind == "int" and not isinstance(v, (int, np.integer)):
            raise DatasetError(f"{where}: field '{key}' must be an integer, got {type(v).__name__}")
        if kind in ("list", "dict") and not isinstance(v, list if kind == "list" else dict):
            raise DatasetError(f"{where}: field '{key}' must be a {kind}, got {type(v).__name__}")
        if kind.startswith("vector"):
            n = int(kind[-1])
            try:
                a = np.asarray(v, dtype=np.float64).reshape(-1)
            except (TypeError, ValueError):
                raise DatasetError(f"{where}: field '{key}' is not numeric") from None
            if a.shape != (n,) or not np.isfinite(a).all():
                raise DatasetError(f"{where}: field '{key}' must be {n} finite numbers, got shape {a.shape}")
    anns = frame["anns"]
    for key in ANN_KEYS:
        if key not in anns:
            raise DatasetError(f"{where}: field 'anns' has no '{key}'")
    n = len(anns["track_tokens"])
    boxes = np.asarray(anns["gt_boxes"], dtype=np.float64).reshape(-1, 7) if n else np.zeros((0, 7))
    if boxes.shape[0] != n or len(anns["gt_names"]) != n or np.asarray(anns["gt_velocity_3d"]).reshape(-1, 3).shape[0] != n:
        raise DatasetError(f"{where}: field 'anns': gt_boxes, gt_names, gt_velocity_3d and track_tokens differ in length")


def read_log(path: str | Path) -> list[dict[str, Any]]:
    """The frames of one OpenScene log pickle, checked (:class:`DatasetError` naming the file, frame
    and field; :class:`~geovla_core.io.PickleRefusedError` naming any class outside the allow-list)."""
    path = Path(path)
    frames = safe_load(path, OPENSCENE_GLOBALS, format_name="OpenScene log")
    if not isinstance(frames, list):
        raise DatasetError(f"{path}: an OpenScene log holds a list of frames, got {type(frames).__name__}")
    for i, frame in enumerate(frames):
        _check_frame(frame, f"{path}: frame {i}")
    return frames


def log_files(data_root: str | Path, split: str) -> list[Path]:
    """``<data_root>/navsim_logs/<split>/*.pkl``, sorted; a clear error when the folder is missing or empty."""
    folder = Path(data_root) / "navsim_logs" / split
    if not folder.is_dir():
        raise DatasetError(f"{folder}: no such log folder (expected <data root>/navsim_logs/<split>/<log>.pkl)")
    files = sorted(folder.glob("*.pkl"))
    if not files:
        raise DatasetError(f"{folder}: no .pkl logs")
    return files


@dataclass(frozen=True)
class LogWindow:
    """One NAVSIM scene's frames: ``frames[num_history - 1]`` is the current frame."""

    log_path: Path
    start: int
    frames: list[dict[str, Any]]
    num_history: int = NUM_HISTORY_FRAMES

    @property
    def current(self) -> dict[str, Any]:
        return self.frames[self.num_history - 1]

    @property
    def token(self) -> str:
        return str(self.current["token"])


def scene_windows(frames: Sequence[dict[str, Any]], log_path: str | Path = "<log>", *,
                  num_history: int = NUM_HISTORY_FRAMES, num_future: int = NUM_FUTURE_FRAMES,
                  frame_interval: int | None = None, has_route: bool = True) -> list[LogWindow]:
    """NAVSIM's ``SceneFilter`` windows of a log (see the module docstring)."""
    n = num_history + num_future
    step = n if frame_interval is None else int(frame_interval)
    if step < 1:
        raise DatasetError(f"frame_interval must be at least 1, got {frame_interval}")
    out = []
    for start in range(0, len(frames), step):
        window = list(frames[start:start + n])
        if len(window) < n:
            continue
        if has_route and len(window[num_history - 1]["roadblock_ids"]) == 0:
            continue
        out.append(LogWindow(Path(log_path), start, window, num_history))
    return out


def quaternion_yaw(q: Sequence[float]) -> float:
    """``pyquaternion.Quaternion(*q).yaw_pitch_roll[0]`` of a (w, x, y, z) quaternion, as NAVSIM computes the ego
    heading, with its arithmetic: normalised first unless of unit length within 1e-14, and pyquaternion's
    ``2 (w z - x y)`` numerator (not the textbook ``w z + x y``; the two differ once pitch and roll are not 0)."""
    q = np.asarray(q, dtype=np.float64).reshape(-1)
    if not abs(1.0 - np.dot(q, q)) < 1e-14:
        n = np.sqrt(np.dot(q, q))
        if n > 0:
            q = q / n
    return float(np.arctan2(2 * (q[0] * q[3] - q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2)))


def relative_poses(origin: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """World poses ``(n, 3)`` in the frame of the pose ``origin``, with NAVSIM's arithmetic
    (``convert_absolute_to_relative_se2_array``: subtract, rotate by ``-heading`` as a matrix product, headings
    normalised through ``arctan2(sin, cos)``), as NAVSIM's ``Scene`` / ``AgentInput`` make the ego's future and
    history."""
    theta = -float(origin[2])
    r = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    rel = np.asarray(poses, dtype=np.float64) - np.asarray(origin, dtype=np.float64)[None]
    rel[..., :2] = rel[..., :2] @ r.T
    rel[:, 2] = np.arctan2(np.sin(rel[:, 2]), np.cos(rel[:, 2]))
    return rel


def frame_pose(frame: dict[str, Any]) -> np.ndarray:
    """The ego's world rear-axle pose ``(x, y, heading)`` of one frame."""
    t = np.asarray(frame["ego2global_translation"], dtype=np.float64).reshape(-1)
    return np.array([t[0], t[1], quaternion_yaw(np.asarray(frame["ego2global_rotation"]).reshape(-1))])
