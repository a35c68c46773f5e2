"""The ego vehicle's box and poses as nuPlan's ``EgoState`` computes them (Chrysler Pacifica parameters).

nuPlan stores the box centre and recomputes the rear axle from it, so :func:`rear_axle` goes centre and back
with nuPlan's own arithmetic: the last bits of the result match NAVSIM's metric caches exactly.
"""

from __future__ import annotations

import numpy as np

__all__ = ["EGO_HALF_LENGTH", "EGO_HALF_WIDTH", "REAR_AXLE_TO_CENTER", "box_center", "rear_axle"]

#: nuplan ``get_pacifica_parameters``: front 4.049 m and rear 1.127 m from the rear axle, width 2.297 m
EGO_HALF_LENGTH, EGO_HALF_WIDTH, REAR_AXLE_TO_CENTER = (4.049 + 1.127) / 2.0, 1.1485, (4.049 + 1.127) / 2.0 - 1.127


def box_center(pose: np.ndarray) -> np.ndarray:
    """The ``(x, y)`` box centre of the ego at rear-axle pose ``(x, y, heading)``."""
    return np.array([pose[0] + REAR_AXLE_TO_CENTER * np.cos(pose[2]), pose[1] + REAR_AXLE_TO_CENTER * np.sin(pose[2])])


def rear_axle(pose: np.ndarray) -> np.ndarray:
    """``EgoState.rear_axle`` of the ego logged at rear-axle pose ``(x, y, heading)``: through the box centre,
    as nuPlan keeps it, and back."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    cx, cy = pose[0] + REAR_AXLE_TO_CENTER * c, pose[1] + REAR_AXLE_TO_CENTER * s
    return np.array([cx + (-REAR_AXLE_TO_CENTER) * c, cy + (-REAR_AXLE_TO_CENTER) * s, pose[2]])
