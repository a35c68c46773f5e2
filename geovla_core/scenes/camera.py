"""A pinhole front camera rigidly mounted on the ego, placed like NAVSIM's ``cam_f0``.

Frames: the ego rear-axle frame is x forward, y left, z up (metres, ground at z = 0). The camera frame
is the usual computer-vision one: x right, y down, z along the optical axis. Pixel ``(u, v)`` has its
centre at ``(u + 0.5, v + 0.5)``; ``u`` runs left to right, ``v`` top to bottom.

Because the camera is fixed on the ego and the road is taken as flat, the ground point seen by every
pixel is the same in the ego frame for every scene; :meth:`Camera.ground_grid` computes it once.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from functools import cached_property
from typing import Any, Mapping

import numpy as np

from geovla_core.errors import ValidationError

__all__ = ["CameraConfig", "Camera", "GroundGrid"]


@dataclass(frozen=True)
class CameraConfig:
    """Resolution, field of view and mounting of the front camera (ego rear-axle frame, metres).

    Defaults: 64 x 128 RGB (small for CPU training), 80 deg horizontal field of view, 1.55 m above the
    ground and 1.7 m ahead of the rear axle (roughly nuPlan's ``cam_f0`` on the Pacifica), pitched 5 deg
    down so that the road fills more of the few rows. ``supersample`` renders ``s x s`` rays per pixel
    and averages them (anti-aliasing); ``max_range`` is how far the ground is drawn before it fades.
    """

    height: int = 64
    width: int = 128
    hfov_deg: float = 80.0
    mount_x: float = 1.7
    mount_y: float = 0.0
    mount_z: float = 1.55
    pitch_deg: float = 5.0
    supersample: int = 2
    max_range: float = 120.0

    def __post_init__(self) -> None:
        for name in ("height", "width", "supersample"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ValidationError(f"CameraConfig.{name} must be a positive integer, got {v!r}")
        if not 10.0 <= float(self.hfov_deg) <= 170.0:
            raise ValidationError(f"CameraConfig.hfov_deg must be in [10, 170], got {self.hfov_deg!r}")
        if not float(self.mount_z) > 0:
            raise ValidationError(f"CameraConfig.mount_z must be above the ground, got {self.mount_z!r}")
        if not -60.0 < float(self.pitch_deg) < 60.0:
            raise ValidationError(f"CameraConfig.pitch_deg must be in (-60, 60), got {self.pitch_deg!r}")
        if not float(self.max_range) > 0:
            raise ValidationError(f"CameraConfig.max_range must be positive, got {self.max_range!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> "CameraConfig":
        data = dict(data or {})
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValidationError(f"unknown camera option(s) {sorted(unknown)}; known: {sorted(cls.__dataclass_fields__)}")
        return cls(**data)


@dataclass(frozen=True)
class GroundGrid:
    """Per-ray geometry of a camera, in the ego frame (rays of the supersampled grid, row-major).

    ``rays`` (P, 3) are direction vectors scaled so their optical-axis component is 1 (a ray
    parameter ``t`` is then the depth). ``hits_ground`` marks rays that meet the ground in front of the
    camera within ``max_range``; for those ``ground_xy`` is the ground point and ``ground_t`` its depth.
    ``footprint`` is the lateral width of the pixel on the ground (m), used to keep thin lines visible.
    """

    rays: np.ndarray
    hits_ground: np.ndarray
    ground_xy: np.ndarray
    ground_t: np.ndarray
    footprint: np.ndarray
    shape: tuple[int, int] = field(default=(0, 0))


class Camera:
    """Pinhole projection and per-pixel rays for a :class:`CameraConfig`."""

    def __init__(self, config: CameraConfig | None = None) -> None:
        self.config = config or CameraConfig()

    # -- intrinsics / extrinsics ---------------------------------------------------------------
    def intrinsics(self, scale: int = 1) -> tuple[float, float, float, float]:
        """``(fx, fy, cx, cy)`` in pixels of an image ``scale`` times the configured size."""
        w, h = self.config.width * scale, self.config.height * scale
        fx = (w / 2.0) / math.tan(math.radians(self.config.hfov_deg) / 2.0)
        return fx, fx, w / 2.0, h / 2.0

    @cached_property
    def rotation(self) -> np.ndarray:
        """``R`` with columns = camera x (right), y (down), z (optical axis) expressed in the ego frame."""
        p = math.radians(self.config.pitch_deg)
        return np.array(
            [[0.0, -math.sin(p), math.cos(p)], [-1.0, 0.0, 0.0], [0.0, -math.cos(p), -math.sin(p)]]
        )

    @property
    def position(self) -> np.ndarray:
        c = self.config
        return np.array([c.mount_x, c.mount_y, c.mount_z], dtype=np.float64)

    def project(self, points_ego: np.ndarray, scale: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Project ego-frame points ``(N, 3)`` (or ``(N, 2)`` on the ground) to pixels.

        Returns ``(uv, depth, visible)``: ``uv`` (N, 2) float pixel coordinates (integer part = pixel
        index), ``depth`` along the optical axis, ``visible`` where the point is in front and in the image.
        """
        p = np.asarray(points_ego, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] not in (2, 3):
            raise ValidationError(f"points must be (N, 2) or (N, 3), got {p.shape}")
        if p.shape[1] == 2:
            p = np.column_stack([p, np.zeros(len(p))])
        cam = (p - self.position) @ self.rotation  # rows: coordinates in the camera frame
        fx, fy, cx, cy = self.intrinsics(scale)
        depth = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.column_stack([fx * cam[:, 0] / depth + cx, fy * cam[:, 1] / depth + cy])
        w, h = self.config.width * scale, self.config.height * scale
        visible = (depth > 1e-3) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        return uv, depth, visible

    # -- rays ----------------------------------------------------------------------------------
    @cached_property
    def ground_grid(self) -> GroundGrid:
        """Rays and ground points of the supersampled pixel grid (computed once per camera)."""
        s = self.config.supersample
        w, h = self.config.width * s, self.config.height * s
        fx, fy, cx, cy = self.intrinsics(s)
        u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        cam_dirs = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1).reshape(-1, 3)
        rays = cam_dirs @ self.rotation.T
        dz = rays[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(dz < -1e-9, -self.config.mount_z / dz, np.inf)
        xy = self.position[:2] + t[:, None] * rays[:, :2]
        dist = np.where(np.isfinite(t), np.hypot(xy[:, 0] - self.position[0], xy[:, 1] - self.position[1]), np.inf)
        hits = np.isfinite(t) & (dist <= self.config.max_range)
        xy = np.where(hits[:, None], xy, 0.0)
        # lateral ground footprint: depth / fx metres per (supersampled) pixel, times s for the output pixel
        footprint = np.where(hits, t / fx * s, np.inf)
        return GroundGrid(rays=rays, hits_ground=hits, ground_xy=xy, ground_t=np.where(hits, t, np.inf),
                          footprint=footprint, shape=(h, w))
