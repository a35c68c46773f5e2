"""DDC, driving direction compliance (weight 0 in v1.1, reported anyway).

Distance travelled by the ego centre while it is in no on-route lane polygon, summed over a rolling
1 s window (11 samples, as NAVSIM's slice ``[t - 10, t]``); max < 2 m -> 1, < 6 m -> 0.5, else 0.
"""

from __future__ import annotations

import numpy as np

from ..constants import (
    DRIVING_DIRECTION_COMPLIANCE_THRESHOLD,
    DRIVING_DIRECTION_HORIZON_S,
    DRIVING_DIRECTION_VIOLATION_THRESHOLD,
    DT,
)
from ..drivable import ONCOMING_TRAFFIC
from ..ego_box import CENTER


def driving_direction_compliance(coords: np.ndarray, areas: np.ndarray) -> np.ndarray:
    centers = coords[:, :, CENTER]
    progress = np.zeros(centers.shape[:2])
    progress[:, 1:] = np.linalg.norm(centers[:, 1:] - centers[:, :-1], axis=-1)
    progress[~areas[:, :, ONCOMING_TRAFFIC]] = 0.0
    horizon = int(DRIVING_DIRECTION_HORIZON_S / DT)
    windows = np.stack([progress[:, max(0, i - horizon): i + 1].sum(axis=-1) for i in range(progress.shape[1])],
                       axis=-1)
    worst = windows.max(axis=-1)
    return np.where(worst < DRIVING_DIRECTION_COMPLIANCE_THRESHOLD, 1.0,
                    np.where(worst < DRIVING_DIRECTION_VIOLATION_THRESHOLD, 0.5, 0.0))
