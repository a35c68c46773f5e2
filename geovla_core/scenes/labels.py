"""Naming what the expert does, from its future poses (used for both logged and generated scenes)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["TURN_LABEL_DEG", "classify_expert", "is_turning"]

TURN_LABEL_DEG = 20.0


def classify_expert(future: np.ndarray, speed: float) -> str:
    """``stationary``, ``left_turn``, ``right_turn``, ``lane_change_left``, ``lane_change_right`` or
    ``straight``, from the 8 future poses (ego frame) and the current speed."""
    p = np.asarray(future, dtype=np.float64)
    if speed < 0.5 and float(np.hypot(*p[-1, :2])) < 1.0:
        return "stationary"
    dh = math.degrees(float(p[-1, 2]))
    if dh >= TURN_LABEL_DEG:
        return "left_turn"
    if dh <= -TURN_LABEL_DEG:
        return "right_turn"
    # a lane change ends roughly parallel but offset; compare with where a constant-curvature arc would be
    if abs(dh) < 10.0 and abs(p[-1, 1]) >= 2.0 and float(p[-1, 0]) > 10.0:
        return "lane_change_left" if p[-1, 1] > 0 else "lane_change_right"
    return "straight"


def is_turning(scenario: str) -> bool:
    return scenario in ("left_turn", "right_turn")
