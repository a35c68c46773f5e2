"""From a predicted trajectory to the 41 proposal states NAVSIM simulates.

Reproduces ``navsim.evaluate.pdm_score.transform_trajectory`` + ``get_trajectory_as_array`` with the
same floating-point steps (nuplan's 3x3 pose matrices, the rear-axle -> centre -> rear-axle round trip of
``EgoState``, scipy ``interp1d``'s linear formula on integer microseconds, heading unwrap and principal
value), so the interpolated states agree with NAVSIM to ~1e-9 m. Quirk 9 of the reference: timestamps are
truncated with ``int(float_seconds * 1e6)``, which at epoch-sized times shifts samples by ~1 us.
"""

from __future__ import annotations

import numpy as np

from .constants import DT, NUM_POSES, REAR_AXLE_TO_CENTER

# proposal state layout (navsim StateIndex)
X, Y, HEADING, VX, VY, AX, AY, STEER, STEER_RATE, ANG_VEL, ANG_ACC = range(11)
STATE_SIZE = 11


def principal_value(angle: np.ndarray) -> np.ndarray:
    """Wrap to [-pi, pi) exactly like nuplan's ``principal_value``."""
    return (angle - (-np.pi)) % (2 * np.pi) + (-np.pi)


def rear_axle_roundtrip(x: np.ndarray, y: np.ndarray, heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """nuplan's EgoState keeps the box centre and recomputes the rear axle from it; reproduce the rounding."""
    c, s = np.cos(heading), np.sin(heading)
    cx = x + REAR_AXLE_TO_CENTER * c
    cy = y + REAR_AXLE_TO_CENTER * s
    return cx + (-REAR_AXLE_TO_CENTER) * c, cy + (-REAR_AXLE_TO_CENTER) * s


def relative_to_absolute(origin: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """``(n, 3)`` ego-frame poses to the world frame through 3x3 matrices, as nuplan does."""
    def mats(p: np.ndarray) -> np.ndarray:
        m = np.zeros((len(p), 3, 3))
        c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
        m[:, 0, 0], m[:, 0, 1], m[:, 0, 2] = c, -s, p[:, 0]
        m[:, 1, 0], m[:, 1, 1], m[:, 1, 2] = s, c, p[:, 1]
        m[:, 2, 2] = 1.0
        return m

    absolute = mats(np.asarray(origin, dtype=np.float64)[None])[0] @ mats(poses)
    return np.stack([absolute[:, 0, 2], absolute[:, 1, 2], np.arctan2(absolute[:, 1, 0], absolute[:, 0, 0])], axis=1)


def _interp_linear(x: np.ndarray, y: np.ndarray, x_new: np.ndarray) -> np.ndarray:
    """scipy ``interp1d(kind='linear')._call_linear`` on integer x (microseconds)."""
    idx = np.searchsorted(x, x_new).clip(1, len(x) - 1)
    lo, hi = idx - 1, idx
    slope = (y[hi] - y[lo]) / (x[hi] - x[lo])[:, None]
    return slope * (x_new - x[lo])[:, None] + y[lo]


def sample_times_us(t0_us: int) -> np.ndarray:
    """The 41 query times of ``get_trajectory_as_array`` (before clipping)."""
    times_s = np.arange(0.0, NUM_POSES * DT + DT, DT)
    times_s += t0_us * 1e-6
    return (times_s * 1e6).astype(np.int64)  # truncation toward zero, as int() in NAVSIM


def interpolate_states(times_us: np.ndarray, linear: np.ndarray, headings: np.ndarray, t0_us: int) -> np.ndarray:
    """Sample an ``InterpolatedTrajectory`` of rear-axle states at the 41 proposal times.

    ``linear`` is ``(n, 7)``: x, y (already round-tripped), vx, vy, ax, ay, steering angle; ``headings`` is
    ``(n,)``. Returns ``(41, 11)`` proposal states (steering rate and angular terms zero, as nuplan's
    ``from_split_state`` builds them).
    """
    times_us = np.asarray(times_us, dtype=np.int64)
    query = np.clip(sample_times_us(t0_us), times_us[0], times_us[-1])
    lin = _interp_linear(times_us, linear, query)
    ang = principal_value(_interp_linear(times_us, np.unwrap(headings[:, None], axis=0), query))[:, 0]
    out = np.zeros((len(query), STATE_SIZE))
    out[:, X], out[:, Y] = rear_axle_roundtrip(lin[:, 0], lin[:, 1], ang)
    out[:, HEADING] = ang
    out[:, VX:STEER + 1] = lin[:, 2:7]
    return out


def initial_state_array(ego) -> np.ndarray:
    """The initial ego state as a proposal state row (``ego_state_to_state_array``)."""
    x, y = rear_axle_roundtrip(np.float64(ego.x), np.float64(ego.y), np.float64(ego.heading))
    return np.array([x, y, ego.heading, ego.vx, ego.vy, ego.ax, ego.ay, ego.tire_steering_angle,
                     ego.tire_steering_rate, ego.angular_velocity, ego.angular_acceleration], dtype=np.float64)


def _initial_linear(init: np.ndarray) -> np.ndarray:
    return np.array([init[X], init[Y], init[VX], init[VY], init[AX], init[AY], init[STEER]])


def agent_proposal_states(ego, poses: np.ndarray, interval_s: float) -> np.ndarray:
    """Ego-frame poses at ``interval_s`` -> the 41 proposal states (``transform_trajectory`` + sampling)."""
    poses = np.asarray(poses, dtype=np.float64)
    init = initial_state_array(ego)
    t0_s = ego.time_us * 1e-6
    horizon = len(poses) * float(interval_s)
    timesteps = np.arange(0.0, horizon, interval_s) + interval_s
    timesteps += t0_s
    n = min(len(timesteps), len(poses))  # zip() in NAVSIM truncates to the shorter
    absolute = relative_to_absolute(init[:3], poses[:n])
    ax_, ay_ = rear_axle_roundtrip(absolute[:, 0], absolute[:, 1], absolute[:, 2])
    times = np.concatenate([[np.int64(ego.time_us)], (timesteps[:n] * 1e6).astype(np.int64)])
    linear = np.zeros((n + 1, 7))
    linear[0] = _initial_linear(init)
    linear[1:, 0], linear[1:, 1] = ax_, ay_
    headings = np.concatenate([[init[HEADING]], absolute[:, 2]])
    return interpolate_states(times, linear, headings, ego.time_us)


def reference_proposal_states(ego, reference: np.ndarray) -> np.ndarray:
    """A world-frame reference (41 or more states at t0 + k * 0.1 s, e.g. PDM-Closed's 51) -> proposal states."""
    reference = np.asarray(reference, dtype=np.float64)
    n = len(reference)
    times = ego.time_us + np.arange(n, dtype=np.int64) * int(DT * 1e6)
    x, y = rear_axle_roundtrip(reference[:, 0], reference[:, 1], reference[:, 2])
    linear = np.zeros((n, 7))
    linear[:, 0], linear[:, 1] = x, y
    extra = min(reference.shape[1] - 3, 5)  # optional vx, vy, ax, ay, steering angle
    linear[:, 2:2 + extra] = reference[:, 3:3 + extra]
    return interpolate_states(times, linear, reference[:, 2], ego.time_us)
