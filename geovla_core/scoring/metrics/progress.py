"""Raw ego progress: projection of the final minus the initial ego CENTRE on the route centreline,
clipped at >= 0 (normalisation against the reference happens in :mod:`..pdms`)."""

from __future__ import annotations

import numpy as np
import shapely

from ..ego_box import CENTER


def raw_progress(coords: np.ndarray, centerline: shapely.LineString | np.ndarray) -> np.ndarray:
    """``(B,)`` raw progress; ``centerline`` is one line or one per proposal."""
    start = shapely.points(coords[:, 0, CENTER])
    end = shapely.points(coords[:, -1, CENTER])
    with np.errstate(invalid="ignore"):
        progress = shapely.line_locate_point(centerline, end) - shapely.line_locate_point(centerline, start)
    return np.clip(progress, 0, None)
