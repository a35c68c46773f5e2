"""On-disk cache of the agent-independent work of each scene (the reference proposal), once per dataset.

One ``.npz`` file per scene (written with ``allow_pickle=False``, read the same way: no code execution),
named after the scene token and holding a fingerprint of the scene's content and of the scorer version, so a
changed scene or scorer never reuses stale numbers. Files are written atomically (temp file + rename), so
parallel workers can share one directory.
"""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
from pathlib import Path

import numpy as np

from .scene import ScoringScene

# part of every fingerprint: bump it whenever the scorer's numbers may change in any bit (simulation, metrics)
CACHE_VERSION = "pdms-v1.1-geovla-3"
_SAFE = re.compile(r"[^A-Za-z0-9._-]+")


def scene_fingerprint(scene: ScoringScene) -> str:
    """sha256 over everything in the scene that the reference proposal depends on: the scalars, ids and
    array shapes in one ``repr``, then the float arrays' bytes (a few large updates, not one per field)."""
    e = scene.ego
    ref = scene.reference_trajectory
    head = (CACHE_VERSION, scene.token, e.x, e.y, e.heading, e.vx, e.vy, e.ax, e.ay, e.time_us,
            e.tire_steering_angle, e.tire_steering_rate, e.angular_velocity, e.angular_acceleration,
            scene.route_lane_ids, scene.centerline.shape, scene.speed_limit_mps,
            [(p.id, p.layer, p.exterior.shape, [r.shape for r in p.interiors]) for p in scene.polygons],
            [(t.token, t.type, t.length, t.width, t.states.shape, t.sizes is not None) for t in scene.tracks],
            None if ref is None else ref.shape)
    h = hashlib.sha256(repr(head).encode())
    parts = [scene.centerline] + [r for p in scene.polygons for r in (p.exterior, *p.interiors)]
    parts += [np.nan_to_num(t.states, nan=1e300) for t in scene.tracks]
    parts += [np.nan_to_num(t.sizes, nan=1e300) for t in scene.tracks if t.sizes is not None]
    if ref is not None:
        parts.append(ref)
    h.update(np.concatenate([np.ravel(np.asarray(p, dtype=np.float64)) for p in parts]).data)
    if ref is not None and scene.reference_time_us is not None:  # only then: scenes without times keep their hash
        h.update(b"reference_time_us" + np.ascontiguousarray(scene.reference_time_us, dtype=np.int64).data)
    return h.hexdigest()


class ReferenceCache:
    """``get``/``put`` dictionaries of numpy arrays per scene token; a directory per dataset."""

    def __init__(self, directory: str | os.PathLike):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)

    def _path(self, token: str) -> Path:
        digest = hashlib.sha1(token.encode()).hexdigest()[:10]
        return self.directory / f"{_SAFE.sub('_', token)[:80]}-{digest}.npz"

    def get(self, token: str, fingerprint: str) -> dict[str, np.ndarray] | None:
        path = self._path(token)
        if not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                if str(data["fingerprint"]) != fingerprint:
                    return None
                return {k: data[k] for k in data.files if k != "fingerprint"}
        except (OSError, ValueError, KeyError):
            return None  # unreadable or partial file: recompute (and overwrite)

    def put(self, token: str, fingerprint: str, arrays: dict[str, np.ndarray]) -> None:
        path = self._path(token)
        fd, tmp = tempfile.mkstemp(dir=self.directory, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, fingerprint=np.array(fingerprint), **arrays)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
