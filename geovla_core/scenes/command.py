"""NAVSIM's navigation-command rule.

Take the point ``lookahead`` (20 m) further along the route centerline than the ego's projection on
it, express it in the ego rear-axle frame, and read its lateral offset ``y``: ``y >= +2 m`` is LEFT,
``y <= -2 m`` is RIGHT, anything in between STRAIGHT; without a route the command is UNKNOWN.
"""

from __future__ import annotations

import numpy as np

from geovla_core.types import Command

from .frames import world_to_ego_points

LOOKAHEAD_M = 20.0
LATERAL_THRESHOLD_M = 2.0

__all__ = ["LOOKAHEAD_M", "LATERAL_THRESHOLD_M", "navsim_command", "route_lookahead_point", "project_on_polyline"]


def project_on_polyline(polyline: np.ndarray, xy: np.ndarray) -> tuple[float, np.ndarray]:
    """Arc length of the closest point of ``polyline`` (N, 2) to ``xy``, and the cumulative arc lengths."""
    pts = np.asarray(polyline, dtype=np.float64)
    seg = np.diff(pts, axis=0)
    seg_len2 = np.maximum((seg**2).sum(1), 1e-12)
    t = np.clip(((np.asarray(xy, dtype=np.float64) - pts[:-1]) * seg).sum(1) / seg_len2, 0.0, 1.0)
    foot = pts[:-1] + t[:, None] * seg
    k = int(np.argmin(((foot - xy) ** 2).sum(1)))
    cum = np.concatenate([[0.0], np.cumsum(np.sqrt(seg_len2))])
    return float(cum[k] + t[k] * np.sqrt(seg_len2[k])), cum


def route_lookahead_point(centerline: np.ndarray, ego_pose: np.ndarray, lookahead: float = LOOKAHEAD_M) -> np.ndarray:
    """The route point ``lookahead`` metres past the ego's projection (clipped to the route's end), world frame."""
    pts = np.asarray(centerline, dtype=np.float64)
    s, cum = project_on_polyline(pts, np.asarray(ego_pose[:2], dtype=np.float64))
    target = min(s + lookahead, cum[-1])
    return np.array([np.interp(target, cum, pts[:, 0]), np.interp(target, cum, pts[:, 1])])


def navsim_command(
    centerline: np.ndarray | None,
    ego_pose: np.ndarray,
    lookahead: float = LOOKAHEAD_M,
    threshold: float = LATERAL_THRESHOLD_M,
) -> Command:
    """The command for an ego at world rear-axle ``ego_pose`` following the route ``centerline`` (M, 2)."""
    if centerline is None or len(centerline) < 2:
        return Command.UNKNOWN
    p = world_to_ego_points(route_lookahead_point(centerline, ego_pose, lookahead), ego_pose)
    if p[1] >= threshold:
        return Command.LEFT
    if p[1] <= -threshold:
        return Command.RIGHT
    return Command.STRAIGHT
