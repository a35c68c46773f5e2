"""nuplan's "is the agent ahead / behind" tests, computed exactly as nuplan does (quirk 1).

``get_agent_relative_angle`` takes ``arccos`` of a dot product WITHOUT clipping: an object exactly ahead
or behind can give a dot product of 1 + 1 ulp, hence NaN, and NaN is neither ahead nor behind. The
float operations below are nuplan's (normalise the offset with ``np.linalg.norm``, then ``np.dot``), so the
NaN cases of the reference fixtures reproduce.
"""

from __future__ import annotations

import numpy as np

from ..constants import AHEAD_ANGLE_DEG, BEHIND_ANGLE_DEG

_AHEAD = np.deg2rad(AHEAD_ANGLE_DEG)
_BEHIND = np.deg2rad(BEHIND_ANGLE_DEG)


def relative_angle(ego_x: float, ego_y: float, ego_heading: float, x: float, y: float) -> float:
    agent_vector = np.array([x - ego_x, y - ego_y])
    ego_vector = np.array([np.cos(ego_heading), np.sin(ego_heading)])
    with np.errstate(invalid="ignore", divide="ignore"):
        # np.linalg.norm of a 1-d float vector is sqrt(x.dot(x)); written out to skip its overhead
        dot = np.dot(ego_vector, agent_vector / np.sqrt(agent_vector.dot(agent_vector)))
        return float(np.arccos(dot))


def relative_angles(ego_x: np.ndarray, ego_y: np.ndarray, ego_heading: np.ndarray, x: np.ndarray,
                    y: np.ndarray) -> np.ndarray:
    """:func:`relative_angle` for arrays, with the same float operations: ``a @ a`` and ``e @ u`` on
    stacked 1x2 / 2x1 operands are BLAS ``ddot`` per row, as ``np.linalg.norm`` and ``np.dot`` of 2-vectors
    (a test checks the two agree bit for bit, NaN cases included)."""
    agent = np.stack([np.asarray(x, dtype=np.float64) - ego_x, np.asarray(y, dtype=np.float64) - ego_y], axis=-1)
    ego = np.stack([np.cos(ego_heading), np.sin(ego_heading)], axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        norm = np.sqrt((agent[:, None, :] @ agent[:, :, None])[:, 0, 0])
        dot = (ego[:, None, :] @ (agent / norm[:, None])[:, :, None])[:, 0, 0]
        return np.arccos(dot)


def is_ahead(angle: float) -> bool:
    return bool(angle < _AHEAD)


def is_behind(angle: float) -> bool:
    return bool(angle > _BEHIND)
