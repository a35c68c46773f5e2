"""DAC, drivable area compliance (0 / 1): zero if at any step a corner lies in no drivable polygon."""

from __future__ import annotations

import numpy as np

from ..drivable import NON_DRIVABLE_AREA


def drivable_area_compliance(areas: np.ndarray) -> np.ndarray:
    """``(B,)`` from the ``(B, T, 3)`` ego-area flags."""
    return np.where(areas[:, :, NON_DRIVABLE_AREA].any(axis=-1), 0.0, 1.0)
