"""Road shape ahead of the ego: straight or curving, curvature, turn radius, heading change."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np

from geovla_core.maps.geometry import arc_lengths, interpolate

if TYPE_CHECKING:
    from geovla_core.maps.roadmap import RoadMap

__all__ = ["RoadShape", "curvature_profile", "road_shape_ahead", "polyline_shape"]

STRAIGHT_HEADING_DEG = 5.0
"""Below this net heading change over the look-ahead the road counts as straight."""


@dataclass(frozen=True)
class RoadShape:
    """Shape of a stretch of road. Angles and curvatures are signed: + is to the left.

    ``mean_curvature`` = heading change / distance (1/m); ``max_curvature`` is the signed value of
    largest magnitude after smoothing over ``window`` m; ``turn_radius`` = 1/|mean_curvature|
    (``inf`` when straight).
    """

    kind: str  # "straight" | "curve_left" | "curve_right"
    distance: float
    heading_change: float
    mean_curvature: float
    max_curvature: float
    turn_radius: float
    lane_ids: tuple[str, ...] = ()

    @property
    def heading_change_deg(self) -> float:
        return float(np.rad2deg(self.heading_change))


def curvature_profile(points: np.ndarray, step: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """``(s, kappa)``: signed curvature at the chord midpoints of the polyline resampled every
    ``step`` m (turning angle between consecutive chords / their spacing). For vertices on a circle
    of radius R this is 1/R up to O(step^2 / R^2)."""
    cum = arc_lengths(points)
    n = max(int(np.ceil(cum[-1] / step)), 2)
    s = np.linspace(0.0, cum[-1], n + 1)
    p = interpolate(points, s, cum)
    d = np.diff(p, axis=0)
    h = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    ds = cum[-1] / n
    if len(h) < 2:
        return np.array([0.5 * cum[-1]]), np.zeros(1)
    return s[1:-1], np.diff(h) / ds


def polyline_shape(points: np.ndarray, *, window: float = 5.0, straight_deg: float = STRAIGHT_HEADING_DEG,
                   lane_ids: Sequence[str] = ()) -> RoadShape:
    """Classify a polyline (in driving order) by its net heading change."""
    cum = arc_lengths(points)
    length = float(cum[-1])
    if length <= 1e-6:
        return RoadShape("straight", 0.0, 0.0, 0.0, 0.0, float("inf"), tuple(lane_ids))
    step = float(np.clip(length / 50.0, 0.25, 1.0))
    s, kappa = curvature_profile(points, step)
    change = float(np.sum(kappa) * (length / max(len(kappa) + 1, 1)))
    span = length - length / (len(kappa) + 1)  # midpoint of the first chord to midpoint of the last
    mean = change / span if span > 0 else 0.0
    change = mean * length  # chord headings sit half a step inside each end: extend to the full length
    k = max(int(round(window / step)), 1)
    smooth = np.convolve(kappa, np.ones(k) / k, mode="valid") if len(kappa) >= k else np.array([kappa.mean()])
    peak = float(smooth[np.argmax(np.abs(smooth))])
    if abs(np.rad2deg(change)) < straight_deg:
        kind = "straight"
    else:
        kind = "curve_left" if change > 0 else "curve_right"
    radius = float("inf") if kind == "straight" or mean == 0 else 1.0 / abs(mean)
    return RoadShape(kind, length, change, mean, peak, radius, tuple(lane_ids))


def road_shape_ahead(rmap: "RoadMap", lane_id: str, s: float, distance: float = 50.0, *,
                     prefer: Sequence[str] | None = None, window: float = 5.0,
                     straight_deg: float = STRAIGHT_HEADING_DEG) -> RoadShape:
    """Shape of the next ``distance`` m along the lane graph from ``s`` on ``lane_id`` (straightest
    successor at splits unless ``prefer`` names the route). ``distance`` may come out shorter at a
    dead end."""
    from geovla_core.maps.routing import path_ahead

    route = path_ahead(rmap, lane_id, s, distance, prefer=prefer)
    return polyline_shape(route.centerline, window=window, straight_deg=straight_deg, lane_ids=route.lane_ids)
