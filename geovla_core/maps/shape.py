"""Road shape ahead of the ego: straight or curving, curvature, turn radius, heading change."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from geovla_core.maps.geometry import arc_lengths

if TYPE_CHECKING:
    from geovla_core.maps.roadmap import RoadMap

__all__ = ["RoadShape", "curvature_profile", "polyline_shape", "road_shape_ahead"]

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


def _heading_function(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(m, h)``: arc length of each segment's midpoint and its unwrapped heading. For vertices on a
    circle the chord direction is the exact tangent at the chord's midpoint, so heading interpolated
    linearly between midpoints turns at exactly 1/R."""
    d = np.diff(points, axis=0)
    seg = np.linalg.norm(d, axis=1)
    keep = seg > 1e-9
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    m = (cum[:-1] + 0.5 * seg)[keep]
    h = np.unwrap(np.arctan2(d[keep, 1], d[keep, 0]))
    return m, h


def curvature_profile(points: np.ndarray, step: float = 1.0, window: float = 5.0,
                      s_range: tuple[float, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(s, kappa)``: signed curvature every ``step`` m, as the heading change over ``window`` m
    centred on ``s`` divided by ``window`` (heading interpolated between segment midpoints),
    optionally only for windows inside ``s_range``."""
    m, h = _heading_function(points)
    if len(m) < 2:
        return np.array([m[0] if len(m) else 0.0]), np.zeros(1)
    a, b = (m[0], m[-1]) if s_range is None else (max(s_range[0], m[0]), min(s_range[1], m[-1]))
    w = max(min(window, b - a), 1e-6)
    lo, hi = a + 0.5 * w, b - 0.5 * w
    s = np.arange(lo, hi + 1e-9, step) if hi > lo else np.array([0.5 * (lo + hi)])
    kappa = (np.interp(s + 0.5 * w, m, h) - np.interp(s - 0.5 * w, m, h)) / w
    return s, kappa


def polyline_shape(points: np.ndarray, *, s_range: tuple[float, float] | None = None, window: float = 5.0,
                   straight_deg: float = STRAIGHT_HEADING_DEG, lane_ids: Sequence[str] = ()) -> RoadShape:
    """Classify a polyline (in driving order), or its stretch ``s_range``, by its net heading change
    (see :class:`RoadShape`). Pass whole lane centerlines with an ``s_range`` rather than cut ones: a
    cut end segment no longer has its chord midpoint where the tangent matches."""
    total = float(arc_lengths(points)[-1])
    s0, s1 = (0.0, total) if s_range is None else (max(0.0, s_range[0]), min(total, s_range[1]))
    length = s1 - s0
    m, h = _heading_function(points)
    if length <= 1e-6 or len(m) < 2:
        return RoadShape("straight", max(length, 0.0), 0.0, 0.0, 0.0, float("inf"), tuple(lane_ids))
    a, b = max(s0, m[0]), min(s1, m[-1])
    if b - a <= 1e-9:  # the stretch lies within one segment: straight by construction
        return RoadShape("straight", length, 0.0, 0.0, 0.0, float("inf"), tuple(lane_ids))
    mean = float((np.interp(b, m, h) - np.interp(a, m, h)) / (b - a))
    change = mean * length  # midpoint headings sit half a segment inside the ends: extend to the full length
    _, kappa = curvature_profile(points, step=min(1.0, window / 4), window=window, s_range=(s0, s1))
    peak = float(kappa[np.argmax(np.abs(kappa))])
    if abs(np.rad2deg(change)) < straight_deg:
        kind = "straight"
    else:
        kind = "curve_left" if change > 0 else "curve_right"
    radius = float("inf") if kind == "straight" or mean == 0 else 1.0 / abs(mean)
    return RoadShape(kind, length, change, mean, peak, radius, tuple(lane_ids))


def road_shape_ahead(rmap: RoadMap, lane_id: str, s: float, distance: float = 50.0, *,
                     prefer: Sequence[str] | None = None, window: float = 5.0,
                     straight_deg: float = STRAIGHT_HEADING_DEG) -> RoadShape:
    """Shape of the next ``distance`` m along the lane graph from ``s`` on ``lane_id`` (straightest
    successor at splits unless ``prefer`` names the route). ``distance`` may come out shorter at a
    dead end."""
    from geovla_core.maps.geometry import concat_polylines
    from geovla_core.maps.routing import path_ahead

    route = path_ahead(rmap, lane_id, s, distance, prefer=prefer)
    full = concat_polylines([rmap.lanes[i].centerline for i in route.lane_ids])
    s0 = float(route.start_s)
    return polyline_shape(full, s_range=(s0, s0 + route.length), window=window, straight_deg=straight_deg,
                          lane_ids=route.lane_ids)
