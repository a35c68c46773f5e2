"""NAVSIM v1.1 submission pickles: read (allow-listed, without navsim) and write (with or without navsim).

The format is what ``navsim/planning/script/run_create_submission_pickle.py`` writes with ``pickle.dump``:
``{"team_name", "authors", "email", "institution", "country / region", "predictions": [{token: Trajectory}]}``
where each ``navsim.common.dataclasses.Trajectory`` has ``poses`` ((n, 3) float, x, y, heading in the ego
rear-axle frame) and ``trajectory_sampling`` (nuPlan ``TrajectorySampling(num_poses, time_horizon,
interval_length)``).

:func:`write_submission` writes the same objects: with NAVSIM importable it pickles NAVSIM's own classes;
without it, it writes the identical byte-level references (module and class names, numpy 1's
``numpy.core`` names so NAVSIM's numpy-1 environment reads it), checked in the tests by reading the file
back and by comparing its globals with a submission written by NAVSIM itself.
"""

from __future__ import annotations

import io
import math
import os
import pickle
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from geovla_core import Trajectory
from geovla_core.errors import DatasetError, TrajectoryError
from geovla_core.io import PickleFormatError, StandIn, safe_load

from .allowlist import SUBMISSION_GLOBALS

TRAJECTORY_CLASS = ("navsim.common.dataclasses", "Trajectory")
SAMPLING_CLASS = ("nuplan.planning.simulation.trajectory.trajectory_sampling", "TrajectorySampling")
HEADER_KEYS = ("team_name", "authors", "email", "institution", "country / region")


class SubmissionError(DatasetError):
    """A submission pickle is malformed; the message names the file and the token or field."""


def _sampling(value: Any, where: str) -> tuple[int, float, float]:
    if not isinstance(value, StandIn) or value.foreign != ".".join(SAMPLING_CLASS):
        raise SubmissionError(f"{where}.trajectory_sampling: expected a TrajectorySampling")
    try:
        n, h, dt = int(value["num_poses"]), float(value["time_horizon"]), float(value["interval_length"])
    except (PickleFormatError, TypeError, ValueError) as exc:
        raise SubmissionError(f"{where}.trajectory_sampling: {exc}") from None
    return n, h, dt


def _trajectory(value: Any, where: str) -> Trajectory:
    if not isinstance(value, StandIn) or value.foreign != ".".join(TRAJECTORY_CLASS):
        got = value.foreign if isinstance(value, StandIn) else type(value).__name__
        raise SubmissionError(f"{where}: expected a navsim Trajectory, got {got}")
    poses = value.get("poses")
    if not isinstance(poses, np.ndarray):
        raise SubmissionError(f"{where}.poses: expected a numpy array, got {type(poses).__name__}")
    n, horizon, interval = _sampling(value.get("trajectory_sampling"), where)
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise SubmissionError(f"{where}.poses: expected shape (n, 3), got {poses.shape}")
    if len(poses) != n or not math.isclose(n * interval, horizon, rel_tol=1e-6):
        raise SubmissionError(f"{where}: {len(poses)} poses do not match its sampling ({n} poses, {horizon:g} s at "
                              f"{interval:g} s)")
    try:  # poses keep their dtype's values exactly (float32 poses are widened without rounding)
        return Trajectory(poses=poses.astype(np.float64), interval_s=interval)
    except TrajectoryError as exc:
        raise SubmissionError(f"{where}: {exc}") from None


def read_submission(path: str | Path) -> dict[str, Trajectory]:
    """``{token: Trajectory}`` of a NAVSIM submission pickle (duplicate tokens are an error)."""
    path = Path(path)
    obj = safe_load(path, SUBMISSION_GLOBALS, format_name="NAVSIM submission")  # PickleFormatError names the file
    if not isinstance(obj, Mapping) or "predictions" not in obj:
        raise SubmissionError(f"{path}: expected a dict with 'predictions' (a NAVSIM submission pickle)")
    preds = obj["predictions"]
    if isinstance(preds, Mapping):
        preds = [preds]
    if not isinstance(preds, list):
        raise SubmissionError(f"{path}: 'predictions' must be a list of {{token: Trajectory}} dicts")
    out: dict[str, Trajectory] = {}
    for i, chunk in enumerate(preds):
        if not isinstance(chunk, Mapping):
            raise SubmissionError(f"{path}: predictions[{i}] is not a dict")
        for token, traj in chunk.items():
            if not isinstance(token, str) or not token:
                raise SubmissionError(f"{path}: predictions[{i}] has a non-string token {token!r}")
            if token in out:
                raise SubmissionError(f"{path}: duplicate prediction for token {token!r}")
            out[token] = _trajectory(traj, f"{path} ({token})")
    return out


def read_submission_header(path: str | Path) -> dict[str, Any]:
    """The submission's team fields (everything but ``predictions``)."""
    obj = safe_load(path, SUBMISSION_GLOBALS, format_name="NAVSIM submission")
    return {k: v for k, v in obj.items() if k != "predictions"} if isinstance(obj, Mapping) else {}


# --------------------------------------------------------------------------------------------- writing
def _foreign(module_name: tuple[str, str], state: dict[str, Any]) -> Any:
    """An instance of a placeholder for a NAVSIM / nuPlan class that is not installed; pickled as that class
    (NEWOBJ + BUILD with ``state``, as pickle writes a plain instance)."""
    obj = _foreign_class(module_name).__new__(_foreign_class(module_name))
    obj.__dict__.update(state)
    return obj


_FOREIGN_CLASSES: dict[tuple[str, str], type] = {}


def _foreign_class(module_name: tuple[str, str]) -> type:
    if module_name not in _FOREIGN_CLASSES:
        module, name = module_name
        _FOREIGN_CLASSES[module_name] = type(name, (), {"__module__": module, "__qualname__": name,
                                                         "_geovla_foreign": module_name})
    return _FOREIGN_CLASSES[module_name]


class _ForeignPickler(pickle._Pickler):
    """The pure-Python pickler (its ``save_global`` can be overridden): writes placeholder classes by
    their foreign name and numpy 2's ``numpy._core`` globals under numpy 1's ``numpy.core`` names."""

    def save_global(self, obj: Any, name: str | None = None) -> None:
        foreign = getattr(obj, "_geovla_foreign", None) if isinstance(obj, type) else None
        module = foreign[0] if foreign else getattr(obj, "__module__", "") or ""
        if foreign or module.startswith("numpy"):
            if module.startswith("numpy._core"):
                module = "numpy.core" + module[len("numpy._core"):]
            self.save(module)
            self.save(foreign[1] if foreign else (name or obj.__qualname__))
            self.write(pickle.STACK_GLOBAL)
            self.memoize(obj)
            return
        super().save_global(obj, name)


def _as_written(traj: Trajectory, navsim_objects: bool | None) -> Any:
    """NAVSIM's own Trajectory when navsim is importable (and not forbidden), else the by-name stand-in."""
    poses = np.ascontiguousarray(traj.poses, dtype=np.float64)
    n, interval = len(poses), float(traj.interval_s)
    if navsim_objects is not False:
        try:
            from navsim.common.dataclasses import Trajectory as NavsimTrajectory
            from nuplan.planning.simulation.trajectory.trajectory_sampling import TrajectorySampling
        except ImportError:
            if navsim_objects:
                raise SubmissionError("navsim_objects=True but navsim / nuplan-devkit are not importable") from None
        else:
            return NavsimTrajectory(poses, TrajectorySampling(num_poses=n, interval_length=interval))
    sampling = _foreign(SAMPLING_CLASS, {"num_poses": n, "time_horizon": n * interval, "interval_length": interval})
    return _foreign(TRAJECTORY_CLASS, {"poses": poses, "trajectory_sampling": sampling})


def write_submission(predictions: Mapping[str, Trajectory | Any], path: str | Path, *, team_name: str = "geovla",
                     authors: Sequence[str] = ("geovla",), email: str = "", institution: str = "",
                     country: str = "", navsim_objects: bool | None = None) -> Path:
    """Write ``{token: Trajectory}`` as a NAVSIM v1.1 submission pickle (written to a temporary file and
    renamed, so a partial file never appears). ``navsim_objects``: force (True) or forbid (False) pickling
    NAVSIM's own classes; default: use them when navsim is importable."""
    from geovla_core.scoring import as_trajectory

    path = Path(path)
    trajs = {token: _as_written(as_trajectory(value, where=f"prediction for {token}"), navsim_objects)
             for token, value in predictions.items()}
    submission = {"team_name": team_name, "authors": list(authors), "email": email, "institution": institution,
                  "country / region": country, "predictions": [trajs]}
    buf = io.BytesIO()
    if any(hasattr(type(t), "_geovla_foreign") for t in trajs.values()):
        _ForeignPickler(buf, protocol=4).dump(submission)
    else:
        pickle.dump(submission, buf, protocol=4)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_bytes(buf.getvalue())
    os.replace(tmp, path)
    return path
