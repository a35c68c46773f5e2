"""Bounds on what a map file may ask for, so a small or pathological file cannot eat the machine.

* Coordinates: every polyline vertex within ``±MAX_ABS_COORD_M`` (1e8 m: UTM northings stay below
  1e7 m); beyond that a file is not in a metric local frame (1e300 gave lengths of ``inf``).
* Sampled geometry: a reader that *generates* vertices from analytic geometry (OpenDRIVE reference
  lines) checks the total lane length it would sample before sampling, against
  ``max(MIN_LANE_KM, LANE_M_PER_BYTE x file size)``: 10 m per byte is 25x the densest real file we have
  (e6mini.xodr, 0.39 m/byte), so only files whose geometry is far larger than their text are refused.
  ``GEOVLA_MAP_MAX_LANE_KM`` sets the bound explicitly.
* Winding: a lane whose heading turns through more than a full circle overlaps itself; repairing such
  an outline (``make_valid``) took minutes, so it is refused, naming the lane.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from geovla_core.errors import MapError
from geovla_core.maps.geometry import MAX_ABS_COORD_M

__all__ = ["MAX_ABS_COORD_M", "MIN_LANE_KM", "LANE_M_PER_BYTE", "max_lane_length_m", "check_lane_length",
           "winding_rad"]

MIN_LANE_KM = 50.0
LANE_M_PER_BYTE = 10.0
ENV_MAX_LANE_KM = "GEOVLA_MAP_MAX_LANE_KM"


def max_lane_length_m(path: str | Path) -> float:
    """The total lane length (m) a map file may ask a reader to sample."""
    env = os.environ.get(ENV_MAX_LANE_KM)
    if env:
        try:
            return float(env) * 1e3
        except ValueError:
            raise MapError(f"{ENV_MAX_LANE_KM}={env!r} is not a number of kilometres") from None
    try:
        size = Path(path).stat().st_size
    except OSError:
        size = 0
    return max(MIN_LANE_KM * 1e3, LANE_M_PER_BYTE * size)


def check_lane_length(path: str | Path, total_m: float, what: str) -> None:
    """Refuse a map whose lanes would total more than :func:`max_lane_length_m` (``what`` says of what)."""
    limit = max_lane_length_m(path)
    if not math.isfinite(total_m) or total_m > limit:
        size = Path(path).stat().st_size if Path(path).exists() else 0
        raise MapError(f"{path}: asks for {total_m / 1e3:.0f} km of lanes ({what}), more than the "
                       f"{limit / 1e3:.0f} km allowed for a {size / 1e3:.1f} KB file; set {ENV_MAX_LANE_KM} "
                       f"(e.g. {ENV_MAX_LANE_KM}={max(1, math.ceil(total_m / 1e3 * 1.1))}) to raise the limit")


def winding_rad(headings: np.ndarray) -> float:
    """Range of the unwrapped heading along a polyline: more than 2 pi means it overlaps itself."""
    if len(headings) < 2:
        return 0.0
    u = np.unwrap(headings)
    return float(u.max() - u.min())
