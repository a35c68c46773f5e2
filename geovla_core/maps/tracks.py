"""Logged traffic stored in map files (e.g. CommonRoad dynamic obstacles).

A map source may offer ``load_tracks(path) -> list[LoggedTrack]`` next to ``load(path)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from geovla_core.maps.geometry import wrap_angle

__all__ = ["LoggedTrack"]


@dataclass(eq=False)
class LoggedTrack:
    """One agent's recorded trajectory.

    ``xy`` is the centre of its box (T, 2) in map metres at ``times`` (T,) seconds, strictly
    increasing; ``heading`` (T,) rad; ``speed`` (T,) m/s; ``velocity`` (T, 2) map-frame m/s when the
    file gives a vector (else derived from speed and heading). ``dt`` is the file's time step.
    ``obstacle_type`` is lower-case: car, truck, bus, pedestrian, bicycle, motorcycle, ... or unknown.
    For a circle shape ``length == width ==`` diameter.
    """

    id: str
    obstacle_type: str
    length: float
    width: float
    dt: float
    times: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    velocity: np.ndarray | None = None
    attributes: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.id = str(self.id)
        self.obstacle_type = str(self.obstacle_type).lower()
        self.times = np.asarray(self.times, dtype=np.float64).reshape(-1)
        n = len(self.times)
        self.xy = np.asarray(self.xy, dtype=np.float64).reshape(n, 2) if n else np.empty((0, 2))
        self.heading = np.asarray(self.heading, dtype=np.float64).reshape(-1)
        self.speed = np.asarray(self.speed, dtype=np.float64).reshape(-1)
        if n == 0:
            raise ValueError(f"track {self.id}: no states")
        if len(self.heading) != n or len(self.speed) != n:
            raise ValueError(f"track {self.id}: times, heading and speed lengths differ")
        if self.velocity is not None:
            self.velocity = np.asarray(self.velocity, dtype=np.float64).reshape(n, 2)
        for name in ("times", "xy", "heading", "speed"):
            if not np.isfinite(getattr(self, name)).all():
                raise ValueError(f"track {self.id}: non-finite {name}")
        if n > 1 and not (np.diff(self.times) > 0).all():
            raise ValueError(f"track {self.id}: times must be strictly increasing")
        if not (self.length > 0 and self.width > 0 and self.dt > 0):
            raise ValueError(f"track {self.id}: length, width and dt must be positive")
        self.length, self.width, self.dt = float(self.length), float(self.width), float(self.dt)

    @property
    def vel(self) -> np.ndarray:
        """Velocity vectors (T, 2): the logged ones, or speed along heading."""
        if self.velocity is not None:
            return self.velocity
        return self.speed[:, None] * np.column_stack([np.cos(self.heading), np.sin(self.heading)])

    @property
    def t_start(self) -> float:
        return float(self.times[0])

    @property
    def t_end(self) -> float:
        return float(self.times[-1])

    def state_at(self, t: float) -> tuple[np.ndarray, float, float] | None:
        """Linearly interpolated ``(xy, heading, speed)`` at time ``t``, or None outside the log."""
        if t < self.times[0] - 1e-9 or t > self.times[-1] + 1e-9:
            return None
        if len(self.times) == 1:
            return self.xy[0].copy(), float(self.heading[0]), float(self.speed[0])
        xy = np.array([np.interp(t, self.times, self.xy[:, 0]), np.interp(t, self.times, self.xy[:, 1])])
        # interpolate heading on the unwrapped angle so it does not jump at +-pi
        h = float(wrap_angle(np.interp(t, self.times, np.unwrap(self.heading))))
        return xy, h, float(np.interp(t, self.times, self.speed))
