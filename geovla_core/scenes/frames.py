"""Ego-vehicle geometry and frame conversions shared by every scene source.

Convention (NAVSIM / nuPlan): the ego pose is the pose of the REAR AXLE, and the ego vehicle is a
Chrysler Pacifica. A box centre ``c`` with heading ``h`` has its rear axle at
``c - REAR_AXLE_TO_CENTER * (cos h, sin h)``, with ``REAR_AXLE_TO_CENTER = (4.049 - 1.127) / 2 = 1.461`` m.
Logged egos are treated as a Pacifica placed with its box centre on the logged box centre, so every
scene uses the same offset whatever the logged vehicle's own length. Other agents are described by
their box centre, as NAVSIM's annotations are.
"""

from __future__ import annotations

import numpy as np

EGO_FRONT_LENGTH = 4.049  # rear axle to front bumper [m]
EGO_REAR_LENGTH = 1.127  # rear axle to rear bumper [m]
EGO_WIDTH = 2.297  # [m]
EGO_HEIGHT = 1.777  # [m]
EGO_LENGTH = EGO_FRONT_LENGTH + EGO_REAR_LENGTH
REAR_AXLE_TO_CENTER = EGO_LENGTH / 2.0 - EGO_REAR_LENGTH  # 1.461 m

__all__ = [
    "EGO_FRONT_LENGTH", "EGO_REAR_LENGTH", "EGO_WIDTH", "EGO_HEIGHT", "EGO_LENGTH", "REAR_AXLE_TO_CENTER",
    "center_to_rear_axle", "rear_axle_to_center", "wrap_angle", "world_to_ego_poses", "ego_to_world_poses",
    "world_to_ego_points", "ego_to_world_points", "rotate_vectors",
]


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def center_to_rear_axle(poses: np.ndarray, offset: float = REAR_AXLE_TO_CENTER) -> np.ndarray:
    """Box-centre poses ``(..., 3)`` to rear-axle poses (moved back by ``offset`` along the heading)."""
    p = np.array(poses, dtype=np.float64, copy=True)
    p[..., 0] -= offset * np.cos(p[..., 2])
    p[..., 1] -= offset * np.sin(p[..., 2])
    return p


def rear_axle_to_center(poses: np.ndarray, offset: float = REAR_AXLE_TO_CENTER) -> np.ndarray:
    """Inverse of :func:`center_to_rear_axle`."""
    return center_to_rear_axle(poses, -offset)


def world_to_ego_points(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """World points ``(..., 2)`` into the frame of ``pose`` = (x, y, heading): x forward, y left."""
    x, y, h = (float(v) for v in pose)
    c, s = np.cos(h), np.sin(h)
    d = np.asarray(points, dtype=np.float64)[..., :2] - np.array([x, y])
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def ego_to_world_points(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Inverse of :func:`world_to_ego_points`."""
    x, y, h = (float(v) for v in pose)
    c, s = np.cos(h), np.sin(h)
    p = np.asarray(points, dtype=np.float64)[..., :2]
    return np.stack([c * p[..., 0] - s * p[..., 1] + x, s * p[..., 0] + c * p[..., 1] + y], axis=-1)


def rotate_vectors(vectors: np.ndarray, angle: float) -> np.ndarray:
    """Rotate vectors ``(..., 2)`` by ``angle`` (use ``-heading`` to go from world to ego axes)."""
    c, s = np.cos(angle), np.sin(angle)
    v = np.asarray(vectors, dtype=np.float64)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def world_to_ego_poses(poses: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """World poses ``(..., 3)`` relative to ``pose`` (headings wrapped to [-pi, pi))."""
    p = np.asarray(poses, dtype=np.float64)
    xy = world_to_ego_points(p[..., :2], pose)
    return np.concatenate([xy, wrap_angle(p[..., 2] - float(pose[2]))[..., None]], axis=-1)


def ego_to_world_poses(poses: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Inverse of :func:`world_to_ego_poses`."""
    p = np.asarray(poses, dtype=np.float64)
    xy = ego_to_world_points(p[..., :2], pose)
    return np.concatenate([xy, wrap_angle(p[..., 2] + float(pose[2]))[..., None]], axis=-1)
