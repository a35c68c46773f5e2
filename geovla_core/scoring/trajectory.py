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
from .errors import SceneFormatError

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


def reference_proposal_states(ego, reference: np.ndarray, times_us: np.ndarray | None = None) -> np.ndarray:
    """A world-frame reference (states at t0 + k * 0.1 s, e.g. PDM-Closed's 51, or at ``times_us``) -> proposal
    states, sampled as NAVSIM's ``get_trajectory_as_array`` samples the stored trajectory."""
    reference = np.asarray(reference, dtype=np.float64)
    n = len(reference)
    if times_us is None:
        times = ego.time_us + np.arange(n, dtype=np.int64) * int(DT * 1e6)
    else:
        times = np.asarray(times_us, dtype=np.int64)
        if times.shape != (n,) or n < 2 or (np.diff(times) <= 0).any():
            raise SceneFormatError(f"reference_time_us: expected {n} increasing times (one per reference state), "
                             f"got shape {times.shape}")
    x, y = rear_axle_roundtrip(reference[:, 0], reference[:, 1], reference[:, 2])
    linear = np.zeros((n, 7))
    linear[:, 0], linear[:, 1] = x, y
    extra = min(reference.shape[1] - 3, 5)  # optional vx, vy, ax, ay, steering angle
    linear[:, 2:2 + extra] = reference[:, 3:3 + extra]
    return interpolate_states(times, linear, reference[:, 2], ego.time_us)


# Batched forms for many scenes at once (one numpy call per step instead of one per scene). Every operation
# is the elementwise operation of the single-scene functions above, applied along a leading scene axis, so
# the states are bit for bit the same.


def _interp_linear_rows(x: np.ndarray, y: np.ndarray, x_new: np.ndarray) -> np.ndarray:
    """:func:`_interp_linear` per row: ``x`` ``(S, n)`` increasing, ``y`` ``(S, n, d)``, ``x_new`` ``(S, m)``."""
    idx = (x[:, None, :] < x_new[:, :, None]).sum(axis=-1).clip(1, x.shape[1] - 1)  # searchsorted, side left
    lo, hi = idx - 1, idx
    xl, xh = np.take_along_axis(x, lo, 1), np.take_along_axis(x, hi, 1)
    yl, yh = np.take_along_axis(y, lo[..., None], 1), np.take_along_axis(y, hi[..., None], 1)
    slope = (yh - yl) / (xh - xl)[..., None]
    return slope * (x_new - xl)[..., None] + yl


def _interpolate_rows(times_us: np.ndarray, linear: np.ndarray, headings: np.ndarray, t0_us: np.ndarray) -> np.ndarray:
    """:func:`interpolate_states` for ``S`` scenes: ``times_us`` ``(S, n)``, ``linear`` ``(S, n, 7)``,
    ``headings`` ``(S, n)``, ``t0_us`` ``(S,)`` -> ``(S, 41, 11)``."""
    times_s = np.arange(0.0, NUM_POSES * DT + DT, DT)[None, :] + t0_us[:, None] * 1e-6
    query = np.clip((times_s * 1e6).astype(np.int64), times_us[:, :1], times_us[:, -1:])
    lin = _interp_linear_rows(times_us, linear, query)
    ang = principal_value(_interp_linear_rows(times_us, np.unwrap(headings, axis=1)[..., None], query))[..., 0]
    out = np.zeros(query.shape + (STATE_SIZE,))
    out[..., X], out[..., Y] = rear_axle_roundtrip(lin[..., 0], lin[..., 1], ang)
    out[..., HEADING] = ang
    out[..., VX:STEER + 1] = lin[..., 2:7]
    return out


def initial_state_arrays(egos) -> np.ndarray:
    """:func:`initial_state_array` of many egos, ``(S, 11)``."""
    e = np.array([(g.x, g.y, g.heading, g.vx, g.vy, g.ax, g.ay, g.tire_steering_angle, g.tire_steering_rate,
                   g.angular_velocity, g.angular_acceleration) for g in egos], dtype=np.float64).reshape(-1, 11)
    e[:, 0], e[:, 1] = rear_axle_roundtrip(e[:, 0], e[:, 1], e[:, 2])
    return e


def _relative_to_absolute_rows(origin: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """:func:`relative_to_absolute` for ``S`` scenes: ``origin`` ``(S, 3)``, ``poses`` ``(S, n, 3)``."""
    def mats(p: np.ndarray) -> np.ndarray:
        m = np.zeros(p.shape[:-1] + (3, 3))
        c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
        m[..., 0, 0], m[..., 0, 1], m[..., 0, 2] = c, -s, p[..., 0]
        m[..., 1, 0], m[..., 1, 1], m[..., 1, 2] = s, c, p[..., 1]
        m[..., 2, 2] = 1.0
        return m

    absolute = mats(origin)[:, None] @ mats(poses)
    return np.stack([absolute[..., 0, 2], absolute[..., 1, 2], np.arctan2(absolute[..., 1, 0], absolute[..., 0, 0])],
                    axis=-1)


def agent_proposal_states_many(egos, poses: list[np.ndarray], intervals: list[float]) -> list[np.ndarray]:
    """:func:`agent_proposal_states` of many scenes; scenes with the same number of poses and interval are
    converted together."""
    out: list[np.ndarray | None] = [None] * len(poses)
    groups: dict[tuple[int, float], list[int]] = {}
    for i, (p, dt) in enumerate(zip(poses, intervals)):
        groups.setdefault((len(p), float(dt)), []).append(i)
    inits = initial_state_arrays(egos)
    t0 = np.array([g.time_us for g in egos], dtype=np.int64)
    for (m, interval_s), idx in groups.items():
        init, t0_us = inits[idx], t0[idx]
        p = np.stack([np.asarray(poses[i], dtype=np.float64) for i in idx])
        steps = np.arange(0.0, m * interval_s, interval_s) + interval_s
        timesteps = steps[None, :] + (t0_us * 1e-6)[:, None]
        n = min(steps.shape[0], m)  # zip() in NAVSIM truncates to the shorter
        absolute = _relative_to_absolute_rows(init[:, :3], p[:, :n])
        ax_, ay_ = rear_axle_roundtrip(absolute[..., 0], absolute[..., 1], absolute[..., 2])
        times = np.concatenate([t0_us[:, None], (timesteps[:, :n] * 1e6).astype(np.int64)], axis=1)
        linear = np.zeros((len(idx), n + 1, 7))
        linear[:, 0] = init[:, [X, Y, VX, VY, AX, AY, STEER]]
        linear[:, 1:, 0], linear[:, 1:, 1] = ax_, ay_
        headings = np.concatenate([init[:, HEADING, None], absolute[..., 2]], axis=1)
        for i, states in zip(idx, _interpolate_rows(times, linear, headings, t0_us)):
            out[i] = states
    return out


def reference_proposal_states_many(egos, references: list[np.ndarray],
                                   times_us: list[np.ndarray | None] | None = None) -> list[np.ndarray]:
    """:func:`reference_proposal_states` of many scenes (grouped by the references' shape; a reference with its own
    times, rare, goes alone)."""
    out: list[np.ndarray | None] = [None] * len(references)
    groups: dict[tuple[int, ...], list[int]] = {}
    for i, r in enumerate(references):
        if times_us is not None and times_us[i] is not None:
            out[i] = reference_proposal_states(egos[i], r, times_us[i])
            continue
        groups.setdefault(np.shape(r), []).append(i)
    t0 = np.array([g.time_us for g in egos], dtype=np.int64)
    for shape, idx in groups.items():
        ref = np.stack([np.asarray(references[i], dtype=np.float64) for i in idx])
        n = shape[0]
        times = t0[idx, None] + np.arange(n, dtype=np.int64)[None, :] * int(DT * 1e6)
        x, y = rear_axle_roundtrip(ref[..., 0], ref[..., 1], ref[..., 2])
        linear = np.zeros((len(idx), n, 7))
        linear[..., 0], linear[..., 1] = x, y
        extra = min(shape[1] - 3, 5)
        linear[..., 2:2 + extra] = ref[..., 3:3 + extra]
        for i, states in zip(idx, _interpolate_rows(times, linear, ref[..., 2], t0[idx])):
            out[i] = states
    return out
