"""Small numpy helpers on 2-D polylines (arrays of shape (N, 2), metres).

They are shared by the map model, the queries and the map sources, so every part of geovla measures
arc length, heading and curvature the same way.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

Pose = tuple[float, float, float]
"""An ego pose ``(x, y, heading)`` in map coordinates; heading in radians, counter-clockwise from +x."""


MAX_ABS_COORD_M = 1e8  # see geovla_core.maps.limits


def as_polyline(points: object, *, what: str = "polyline", min_points: int = 2) -> np.ndarray:
    """Return ``points`` as a C-contiguous float64 array of shape (N, 2), N >= ``min_points``.

    Raises ``ValueError`` (callers wrap it into a :class:`~geovla_core.errors.MapError` naming the
    file and element) for a wrong shape, too few points or non-finite coordinates.
    """
    arr = np.ascontiguousarray(np.asarray(points, dtype=np.float64))
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{what} must have shape (N, 2), got {arr.shape}")
    if arr.shape[0] < min_points:
        raise ValueError(f"{what} needs at least {min_points} points, got {arr.shape[0]}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{what} has non-finite coordinates")
    big = float(np.abs(arr).max()) if arr.size else 0.0
    if big > MAX_ABS_COORD_M:
        raise ValueError(f"{what} has a coordinate of {big:.3g} m, beyond the +-{MAX_ABS_COORD_M:.0e} m a map "
                         f"frame in metres can hold (is it in another unit or corrupted?)")
    return arr


def drop_duplicate_points(points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Remove consecutive points closer than ``tol`` (keeps the first and the last point)."""
    if len(points) < 2:
        return points
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    keep = np.concatenate([[True], step > tol])
    out = points[keep]
    if len(out) == 1:  # every point coincided: keep the two ends so the shape stays (N>=2, 2)
        out = points[[0, -1]]
    return out


def arc_lengths(points: np.ndarray) -> np.ndarray:
    """Cumulative arc length at each vertex, starting at 0."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def interpolate(points: np.ndarray, s: np.ndarray | float, cum: np.ndarray | None = None) -> np.ndarray:
    """Points at arc lengths ``s`` (clipped to the polyline), shape (len(s), 2) or (2,) for a scalar."""
    cum = arc_lengths(points) if cum is None else cum
    s_arr = np.clip(np.atleast_1d(np.asarray(s, dtype=np.float64)), 0.0, cum[-1])
    out = np.column_stack([np.interp(s_arr, cum, points[:, 0]), np.interp(s_arr, cum, points[:, 1])])
    return out[0] if np.ndim(s) == 0 else out


def resample(points: np.ndarray, n: int) -> np.ndarray:
    """``n`` points equally spaced in arc length along ``points`` (first and last kept)."""
    cum = arc_lengths(points)
    return interpolate(points, np.linspace(0.0, cum[-1], max(int(n), 2)), cum)


def segment_headings(points: np.ndarray) -> np.ndarray:
    """Heading (rad) of each of the N-1 segments."""
    d = np.diff(points, axis=0)
    return np.arctan2(d[:, 1], d[:, 0])


def heading_at(points: np.ndarray, s: np.ndarray | float, cum: np.ndarray | None = None) -> np.ndarray:
    """Heading of the segment containing arc length ``s``."""
    cum = arc_lengths(points) if cum is None else cum
    s_arr = np.atleast_1d(np.asarray(s, dtype=np.float64))
    idx = np.clip(np.searchsorted(cum, s_arr, side="right") - 1, 0, len(points) - 2)
    h = segment_headings(points)[idx]
    return h[0] if np.ndim(s) == 0 else h


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def centerline_from_bounds(left: np.ndarray, right: np.ndarray, n: int | None = None) -> np.ndarray:
    """Centre line of a lane as the mean of its two bounds resampled at equal relative arc length.

    Used by sources (CommonRoad, Lanelet2) that store only the bounds. ``n`` defaults to the larger
    vertex count of the two bounds.
    """
    n = max(len(left), len(right)) if n is None else n
    return 0.5 * (resample(left, n) + resample(right, n))


def to_ego(points: np.ndarray, pose: Pose) -> np.ndarray:
    """Map-frame points -> ego frame (x forward, y left) of ``pose``."""
    x, y, h = pose
    c, s = np.cos(h), np.sin(h)
    d = np.asarray(points, dtype=np.float64) - np.array([x, y])
    return np.column_stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]]).reshape(d.shape)


def from_ego(points: np.ndarray, pose: Pose) -> np.ndarray:
    """Ego-frame points of ``pose`` -> map frame (inverse of :func:`to_ego`)."""
    x, y, h = pose
    c, s = np.cos(h), np.sin(h)
    p = np.asarray(points, dtype=np.float64)
    out = np.column_stack([c * p[..., 0] - s * p[..., 1] + x, s * p[..., 0] + c * p[..., 1] + y])
    return out.reshape(p.shape)


def concat_polylines(parts: Sequence[np.ndarray], tol: float = 1e-6) -> np.ndarray:
    """Join polylines end to start into one, dropping the duplicated joint vertices."""
    if not parts:
        raise ValueError("no polylines to join")
    out = [np.asarray(parts[0], dtype=np.float64)]
    for p in parts[1:]:
        p = np.asarray(p, dtype=np.float64)
        if np.linalg.norm(p[0] - out[-1][-1]) <= tol:
            p = p[1:]
        out.append(p)
    return drop_duplicate_points(np.concatenate(out, axis=0))


def substring(points: np.ndarray, s0: float, s1: float, cum: np.ndarray | None = None) -> np.ndarray:
    """The part of a polyline between arc lengths ``s0 < s1`` (clipped to the line), >= 2 points."""
    cum = arc_lengths(points) if cum is None else cum
    s0, s1 = float(np.clip(s0, 0.0, cum[-1])), float(np.clip(s1, 0.0, cum[-1]))
    if s1 < s0:
        s0, s1 = s1, s0
    inner = (cum > s0) & (cum < s1)
    ends = interpolate(points, np.array([s0, s1]), cum)
    return np.vstack([ends[:1], points[inner], ends[1:]])


def project_point(points: np.ndarray, xy: np.ndarray, cum: np.ndarray | None = None) -> tuple[float, float, float, int]:
    """Closest point of a polyline to the point ``xy``: ``(s, distance, lateral, segment)`` where ``s``
    is its arc length, ``lateral`` the signed distance (+ left of the polyline's direction) and
    ``segment`` the index of the segment it lies on. Plain numpy, O(N), no shapely call overhead."""
    cum = arc_lengths(points) if cum is None else cum
    a = points[:-1]
    d = points[1:] - a
    l2 = np.einsum("ij,ij->i", d, d)
    rel = np.asarray(xy, dtype=np.float64) - a
    t = np.clip(np.einsum("ij,ij->i", rel, d) / np.where(l2 > 0, l2, 1.0), 0.0, 1.0)
    off = rel - t[:, None] * d
    dist2 = np.einsum("ij,ij->i", off, off)
    i = int(np.argmin(dist2))
    dist = float(np.sqrt(dist2[i]))
    cross = d[i, 0] * rel[i, 1] - d[i, 1] * rel[i, 0]
    return float(cum[i] + t[i] * np.sqrt(l2[i])), dist, dist if cross >= 0 else -dist, i
