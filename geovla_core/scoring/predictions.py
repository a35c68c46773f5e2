"""Predictions keyed by scene token: the file formats and the conversion to :class:`Trajectory`.

Two file formats (see ``docs/predictions-format.md``):

* JSON: ``{"format": "geovla-predictions/1", "predictions": {"<token>": {"poses": [[x, y, heading], ...],
  "interval_length": 0.5}, ...}}`` (a bare ``{"<token>": {...}}`` mapping is accepted too);
* JSONL: one object a line, ``{"token": "<token>", "poses": [[x, y, heading], ...], "interval_length": 0.5}``.

Poses are in the rear-axle frame of the scene's current ego pose (x forward, y left, heading
counter-clockwise, metres and radians); the first pose is at ``interval_length`` seconds, the current pose is
not repeated (NAVSIM: 8 poses at 0.5 s). The file is checked when read (structure, duplicate tokens, with the
line number); each trajectory's values are checked when its scene is scored, so one bad prediction makes one
counted invalid scene with the reason rather than aborting the run.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import TrajectoryError
from ..types import InvalidPlan, Trajectory
from .constants import HORIZON_S
from .errors import PredictionError
from .jsonl import json_lines

PREDICTIONS_FORMAT = "geovla-predictions/1"


def as_trajectory(value: Any, where: str = "prediction") -> Trajectory:
    """A :class:`Trajectory` from a Trajectory, a ``{"poses", "interval_length"}`` mapping or an ``(n, 3)``
    array (0.5 s apart); checks what NAVSIM needs: finite poses, a positive interval, a 4 s horizon."""
    if isinstance(value, InvalidPlan):
        raise PredictionError(f"{where}: invalid plan ({value.reason})")
    if isinstance(value, Mapping) and value.get("invalid") is not None and value.get("poses") is None:
        raise PredictionError(f"{where}: invalid plan ({value['invalid']})")
    try:
        if isinstance(value, Trajectory):
            traj = value
        elif isinstance(value, Mapping):
            _check_numbers(value.get("poses"), where)
            traj = Trajectory.from_dict(value, where=where)
        else:
            traj = Trajectory(poses=np.asarray(value, dtype=np.float64))
    except TrajectoryError as exc:
        raise PredictionError(str(exc) if str(exc).startswith(where) else f"{where}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise PredictionError(f"{where}: not a trajectory ({exc})") from None
    if np.any(traj.anchor != 0.0):
        raise PredictionError(f"{where}: poses must be in the current ego frame (anchor {traj.anchor.tolist()} != 0)")
    if traj.horizon_s < HORIZON_S - 1e-6:
        raise PredictionError(
            f"{where}: horizon {traj.horizon_s:g} s ({traj.num_poses} poses x {traj.interval_s:g} s) is shorter "
            f"than the {HORIZON_S:g} s NAVSIM scores")
    return traj


def _check_numbers(poses: Any, where: str) -> None:
    """Poses read from JSON must be numbers: a string ("1.0") or a boolean is an error, not a coordinate."""
    if not isinstance(poses, (list, tuple)):
        return  # arrays and other shapes are checked by Trajectory
    for i, row in enumerate(poses):
        for j, v in enumerate(row if isinstance(row, (list, tuple)) else [row]):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise PredictionError(f"{where}: poses[{i}][{j}] is {type(v).__name__} {v!r}, expected a number")


def _duplicate_line(text: str, token: str) -> int | None:
    """Line of the second ``"token":`` key in ``text`` (for the duplicate-token error)."""
    hits = [m.start() for m in re.finditer(re.escape(json.dumps(token)) + r"\s*:", text)]
    return text.count("\n", 0, hits[1]) + 1 if len(hits) > 1 else None


def _no_duplicates(path: Path, text: str):
    def hook(pairs: list[tuple[str, Any]]) -> dict:
        seen: dict[str, Any] = {}
        for k, v in pairs:
            if k in seen:
                line = _duplicate_line(text, k)
                what = "prediction for scene token" if isinstance(v, Mapping) and "poses" in v else "key"
                raise PredictionError(f"{path}{f':{line}' if line else ''}: duplicate {what} {k!r}")
            seen[k] = v
        return seen
    return hook


def _entry(obj: Any, where: str) -> dict:
    if not isinstance(obj, Mapping) or "poses" not in obj:
        raise PredictionError(f"{where}: expected an object with 'poses' (and optional 'interval_length')")
    interval = obj.get("interval_length", obj.get("interval_s", 0.5))
    if isinstance(interval, bool) or not isinstance(interval, (int, float)) or not math.isfinite(interval):
        raise PredictionError(f"{where}.interval_length: expected a finite number, got {interval!r}")
    entry = {"poses": obj["poses"], "interval_length": float(interval)}
    if obj.get("invalid") is not None:  # a plan the planner marked invalid (InvalidPlan.to_dict): scored invalid
        entry["invalid"] = str(obj["invalid"])
    return entry


def load_predictions(path: str | Path) -> dict[str, dict]:
    """Read a predictions file (.json or .jsonl) into ``{token: {"poses", "interval_length"}}``."""
    path = Path(path)
    if not path.is_file():
        raise PredictionError(f"{path}: predictions file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise PredictionError(f"{path}: not UTF-8 text (predictions files are UTF-8 JSON)") from None
    out: dict[str, dict] = {}
    if path.suffix == ".jsonl":
        for where, obj in json_lines(text.splitlines(), path, PredictionError):
            token = obj.get("token") if isinstance(obj, Mapping) else None
            if not isinstance(token, str) or not token:
                raise PredictionError(f"{where}: expected a 'token' string")
            if token in out:
                raise PredictionError(f"{where}: duplicate prediction for scene token {token!r}")
            out[token] = _entry(obj, f"{where} ({token})")
        return out
    try:
        obj = json.loads(text, object_pairs_hook=_no_duplicates(path, text))
    except json.JSONDecodeError as exc:
        raise PredictionError(f"{path}: invalid JSON at line {exc.lineno} ({exc.msg})") from None
    if isinstance(obj, Mapping) and "predictions" in obj:
        fmt = obj.get("format", PREDICTIONS_FORMAT)
        if fmt != PREDICTIONS_FORMAT:
            raise PredictionError(f"{path}: unsupported predictions format {fmt!r} (expected {PREDICTIONS_FORMAT!r})")
        obj = obj["predictions"]
    if not isinstance(obj, Mapping):
        raise PredictionError(f"{path}: expected an object mapping scene tokens to trajectories")
    for token, entry in obj.items():
        out[token] = _entry(entry, f"{path} ({token})")
    return out


def dump_predictions(predictions: Mapping[str, Trajectory | InvalidPlan], path: str | Path) -> None:
    """Write ``{token: Trajectory}`` as a predictions file (.json or .jsonl by suffix), atomically; an
    :class:`InvalidPlan` is written with ``"poses": null`` and its reason (scored invalid when read back)."""
    from ..atomic import atomic_write_text

    path = Path(path)
    rows = {t: tr.to_dict() if isinstance(tr, InvalidPlan)
            else {"poses": np.asarray(tr.poses).tolist(), "interval_length": tr.interval_s}
            for t, tr in predictions.items()}
    if path.suffix == ".jsonl":
        atomic_write_text(path, "".join(json.dumps({"token": t, **r}) + "\n" for t, r in rows.items()))
    else:
        atomic_write_text(path, json.dumps({"format": PREDICTIONS_FORMAT, "predictions": rows}))
