"""Batch re-simulation of proposals: NAVSIM's LQR tracker driving a kinematic bicycle model.

A re-implementation of ``PDMSimulator`` (``BatchLQRTracker`` + ``BatchKinematicBicycleModel``) with the
parameters in :mod:`.constants`, vectorised over proposals. The tracker only reads x, y, heading of the
proposal states (quirk 8: velocities and curvatures come from a regularised least-squares fit of the poses);
the initial ego state (including steering angle and accelerations) seeds the simulation.
"""

from __future__ import annotations

import functools

import numpy as np

from . import constants as C
from .trajectory import (
    ANG_ACC,
    ANG_VEL,
    AX,
    AY,
    HEADING,
    STEER,
    STEER_RATE,
    VX,
    VY,
    X,
    Y,
    principal_value,
)


def normalize_angle(a: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(a), np.cos(a))


def _scales(m: int, dt: float) -> np.ndarray:
    """Per unknown of a fit (the initial value, then m - 1 rates): its factor in every pose step it moves."""
    s = np.full(m, dt**2)
    s[0] = dt
    return s


def _reverse_cumsum(x: np.ndarray) -> np.ndarray:
    return np.cumsum(x[..., ::-1], axis=-1)[..., ::-1]


def _profile(initial: np.ndarray, derivatives: np.ndarray, dt: float) -> np.ndarray:
    cumsum = np.cumsum(derivatives * dt, axis=-1)
    return initial[..., None] + np.pad(cumsum, [(0, 0), (1, 0)], mode="constant")


@functools.lru_cache(maxsize=8)
def _velocity_normal_inverse(m: int, dt: float, jerk_penalty: float) -> np.ndarray:
    """``(A^T A + P)^-1`` of the velocity fit, the same for every proposal: A's column j is ``(cos h_i, sin h_i)
    * s_j`` in the steps i >= j, so ``(A^T A)[j, k] = s_j s_k (m - max(j, k))`` (``cos^2 + sin^2 = 1``)."""
    s = _scales(m, dt)
    idx = np.arange(m)
    normal = np.outer(s, s) * (m - np.maximum(idx[:, None], idx[None, :]))
    # nuplan's "banded difference matrix": the second assignment OVERWRITES the first, so all but the
    # last +1 are lost and the "jerk" penalty mostly penalises accelerations. Reproduced on purpose.
    band = np.zeros((m - 2, m - 1))
    eye = np.eye(m - 2)
    band[:, 1:] = eye
    band[:, :-1] = -eye
    r = np.block([np.zeros((m - 2, 1)), band])
    out = np.linalg.inv(normal + jerk_penalty * (r.T @ r))
    out.flags.writeable = False  # shared by every call (cached)
    return out


def _apply(matrix: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``rows @ matrix.T``, summed term after term: a row's result never depends on the other rows (BLAS
    solves and products of many right-hand sides do, in the last bits, with the batch size)."""
    out = rows[:, :1] * matrix[:, 0]
    for j in range(1, rows.shape[1]):
        out += rows[:, j:j + 1] * matrix[:, j]
    return out


def _fit_velocity(xy_disp: np.ndarray, headings: np.ndarray, dt: float, jerk_penalty: float):
    """NAVSIM's regularised least squares ``(A^T A + P)^-1 A^T y`` of the initial velocity and the
    accelerations; ``A^T y`` is a reverse running sum of each step's displacement along its heading.

    The same normal equations as NAVSIM's ``pinv`` + ``einsum``, formed in closed form: the solution is the
    least-squares one up to rounding."""
    m = headings.shape[1]
    along = np.cos(headings) * xy_disp[..., 0] + np.sin(headings) * xy_disp[..., 1]
    rhs = _scales(m, dt) * _reverse_cumsum(along)
    x = _apply(_velocity_normal_inverse(m, dt, jerk_penalty), rhs)
    return x[:, 0], x[:, 1:]


def _fit_curvature(heading_disp: np.ndarray, velocity: np.ndarray, dt: float, penalty: float):
    """NAVSIM's regularised least squares of the initial curvature and the curvature rates.

    With ``A = diag(v) L D`` (L: lower-triangular ones, D: the scales) the normal equations
    ``(D L^T V L D + Q) x = A^T y`` become, for ``z = L D x`` (the curvature profile times dt), the
    tridiagonal ``(V + L^-T D^-1 Q D^-1 L^-1) z = v * y`` (V = diag(v^2)): an exact substitution, so the
    solution equals the least-squares one up to rounding. Solved for all rows at once by elimination along
    the horizon (symmetric positive definite: no pivoting needed)."""
    b, m = heading_disp.shape
    s = _scales(m, dt)
    q = np.full(m, penalty)
    q[0] = C.INITIAL_CURVATURE_PENALTY
    q = q / s**2
    off = -q[1:]  # the (j, j + 1) and (j + 1, j) entries
    diag = velocity**2 + np.append(q[:-1] + q[1:], q[-1])
    z = _solve_tridiagonal(diag, off, velocity * heading_disp)
    x = np.diff(z, axis=1, prepend=0.0) / s
    return x[:, 0], x[:, 1:]


def _solve_tridiagonal(diag: np.ndarray, off: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Per row, the symmetric tridiagonal system with ``diag`` (B, m) and the shared ``off`` (m - 1,)."""
    b, m = diag.shape
    ratio = np.empty((b, max(m - 1, 0)))
    y = np.empty((b, m))
    pivot = diag[:, 0]
    y[:, 0] = rhs[:, 0] / pivot
    for i in range(1, m):
        ratio[:, i - 1] = off[i - 1] / pivot
        pivot = diag[:, i] - off[i - 1] * ratio[:, i - 1]
        y[:, i] = (rhs[:, i] - off[i - 1] * y[:, i - 1]) / pivot
    for i in range(m - 2, -1, -1):
        y[:, i] -= ratio[:, i] * y[:, i + 1]
    return y


def velocity_curvature_profiles(poses: np.ndarray, dt: float = C.DT) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares velocity (B, N-1) and curvature (B, N-1) profiles of ``(B, N, 3)`` poses."""
    diff = np.diff(poses, axis=1)
    xy_disp, heading_disp = diff[..., :2], normalize_angle(diff[..., 2])
    v0, accel = _fit_velocity(xy_disp, poses[:, :-1, 2], dt, C.JERK_PENALTY)
    velocity = _profile(v0, accel, dt)
    k0, kdot = _fit_curvature(heading_disp, velocity, dt, C.CURVATURE_RATE_PENALTY)
    return velocity, _profile(k0, kdot, dt)


def _running(x: np.ndarray) -> np.ndarray:
    """Sums of ``x``'s rows before each row (0 before the first), added row after row like ``np.cumsum``."""
    out = np.empty_like(x)
    out[0] = 0.0
    if len(x) > 1:
        out[1] = x[0]
    for k in range(2, len(x)):
        np.add(out[k - 1], x[k - 1], out=out[k])
    return out


def _total(x: np.ndarray) -> np.ndarray:
    """The sum of ``x``'s rows, added row after row (the last term of ``np.cumsum``, not np.sum's pairwise)."""
    out = x[0].copy()
    for k in range(1, len(x)):
        out += x[k]
    return out


class _Tracker:
    """``BatchLQRTracker`` with the 3x3 lateral algebra written out per component.

    The lateral step matrices are unit upper triangular, so the products NAVSIM forms with ``einsum`` reduce
    to a few multiply-adds; the terms are summed in einsum's order (zero terms dropped, which is exact), so
    results agree with NAVSIM's to rounding level while avoiding ~2,000 small einsum calls per scene.
    Arrays over the horizon are horizon-major, ``(horizon, rows)``: the sequential sums over the horizon
    then run row after row over all proposals (``np.cumsum`` along a short last axis is several times slower).
    """

    def __init__(self, proposals: np.ndarray, dt: float = C.DT):
        self.poses = proposals[..., :3]
        self.dt = dt
        self.n = C.TRACKING_HORIZON
        self.velocity, self.curvature = velocity_curvature_profiles(self.poses, dt)
        self.sin_ref, self.cos_ref = np.sin(self.poses[..., 2]), np.cos(self.poses[..., 2])
        b, num = self.velocity.shape
        # reference velocity and curvature window for every tracking index, precomputed
        self.v_ref = np.empty((num, b))
        self.curv = np.empty((num, self.n, b))
        curvature = self.curvature.T
        for index in range(num):
            ref_idx = min(index + self.n, num - 1)
            self.v_ref[index] = self.velocity[:, ref_idx]
            length = ref_idx - index
            self.curv[index, :length] = curvature[index:ref_idx]
            self.curv[index, length:] = curvature[ref_idx]
        self.b2_prev = _running(np.full((self.n, 1), dt))  # B[2] before each step: the same for every row

    def commands(self, index: int, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dt, n = self.dt, self.n
        ref = self.poses[:, index]
        dx, dy = states[:, X] - ref[:, 0], states[:, Y] - ref[:, 1]
        lat_err = -dx * self.sin_ref[:, index] + dy * self.cos_ref[:, index]
        head_err = normalize_angle(states[:, HEADING] - ref[:, 2])
        v0 = states[:, VX]
        v_ref = self.v_ref[index]

        b = len(v0)
        accel = np.zeros(b)
        steer_rate = np.zeros(b)
        stop = (v_ref <= C.STOPPING_VELOCITY) & (v0 <= C.STOPPING_VELOCITY)
        accel[stop] = -C.STOPPING_PROPORTIONAL_GAIN * (v0[stop] - v_ref[stop])
        if not stop.all():
            go = ~stop if stop.any() else slice(None)  # all rows: views instead of copies
            bb = n * dt
            err = v0[go] + 0.0 - v_ref[go]
            accel[go] = (-1 / (bb * C.Q_LONGITUDINAL * bb + C.R_LONGITUDINAL)) * bb * C.Q_LONGITUDINAL * err
            steer_rate[go] = self._lateral(lat_err[go], head_err[go], states[go, STEER], v0[go], accel[go],
                                           self.curv[index][:, go])
        return accel, steer_rate

    def _lateral(self, e_lat: np.ndarray, e_head: np.ndarray, steer: np.ndarray, v0: np.ndarray, accel: np.ndarray,
                 curvature: np.ndarray) -> np.ndarray:
        dt = self.dt
        # the velocity over the horizon: v0 plus the running sum of the constant acceleration command
        velocity = v0 + _running(np.broadcast_to(accel * dt, curvature.shape))
        vd = velocity * dt  # A[0, 1] of each step matrix
        w = vd / C.EGO_WHEEL_BASE  # A[1, 2] (velocity * dt / wheel base)
        c = -velocity * curvature * dt  # affine heading term
        # Unrolled recursion A <- S_k A, B <- S_k B + [0, 0, dt], g <- S_k g + [0, c_k, 0] over the horizon;
        # the running sums are sequential (like the loop), unlike np.sum's pairwise reduction.
        terms = np.stack([w, w * self.b2_prev, c], axis=1)  # (horizon, 3, rows): A[1, 2], B[1], g[1] summands
        prev = _running(terms)  # A[1, 2], B[1], g[1] before each step
        a12, b1, g1 = prev[-1] + terms[-1]
        a01, a02, b0, g0 = _total(np.concatenate([vd[:, None], vd[:, None] * prev], axis=1))
        q0, q1, _ = C.Q_LATERAL  # q2 = 0 drops the steering-angle error term exactly
        e0 = e_lat + a01 * e_head + a02 * steer + g0
        e1 = e_head + a12 * steer + g1
        e1 = np.arctan2(np.sin(e1), np.cos(e1))
        btq0, btq1 = b0 * q0, b1 * q1
        inv = -1 / ((btq0 * b0 + btq1 * b1) + C.R_LATERAL)
        return inv * (btq0 * e0 + btq1 * e1)


def _propagate(states: np.ndarray, accel_cmd: np.ndarray, steer_rate_cmd: np.ndarray, dt: float) -> np.ndarray:
    """One Euler step of ``BatchKinematicBicycleModel.propagate_state`` (first-order command delays)."""
    accel, steer = states[:, AX], states[:, STEER]
    ideal_steer = dt * steer_rate_cmd + steer
    new_accel = dt / (dt + C.ACCEL_TIME_CONSTANT) * (accel_cmd - accel) + accel
    new_steer = dt / (dt + C.STEERING_ANGLE_TIME_CONSTANT) * (ideal_steer - steer) + steer
    new_steer_rate = (new_steer - steer) / dt

    v = states[:, VX]
    h = states[:, HEADING]
    out = states.copy()
    out[:, X] = states[:, X] + v * np.cos(h) * dt
    out[:, Y] = states[:, Y] + v * np.sin(h) * dt
    out[:, HEADING] = principal_value(h + v * np.tan(steer) / C.EGO_WHEEL_BASE * dt)
    out[:, VX] = v + new_accel * dt
    out[:, VY] = 0.0
    out[:, STEER] = np.clip(steer + new_steer_rate * dt, -C.MAX_STEERING_ANGLE, C.MAX_STEERING_ANGLE)
    out[:, ANG_VEL] = out[:, VX] * np.tan(out[:, STEER]) / C.EGO_WHEEL_BASE
    out[:, AX] = new_accel
    out[:, AY] = 0.0
    out[:, ANG_ACC] = (out[:, ANG_VEL] - states[:, ANG_VEL]) / dt
    out[:, STEER_RATE] = new_steer_rate
    return out


def simulate(proposals: np.ndarray, initial_state: np.ndarray, dt: float = C.DT) -> np.ndarray:
    """Re-simulate ``(B, T, >=3)`` proposal states from the initial ego state(s); returns ``(B, T, 11)``.

    ``initial_state`` is one ``(11,)`` state for all proposals or ``(B, 11)``, one per proposal, so
    proposals of many scenes can be simulated in one batch (the per-step cost is mostly fixed overhead).
    """
    proposals = np.asarray(proposals, dtype=np.float64)
    if proposals.ndim != 3 or proposals.shape[2] < 3:
        raise ValueError(f"proposals must be (B, T, >=3), got {proposals.shape}")
    b, t = proposals.shape[:2]
    tracker = _Tracker(proposals, dt)
    out = np.zeros((b, t, 11))
    out[:, 0] = initial_state
    for i in range(1, t):
        accel, steer_rate = tracker.commands(i - 1, out[:, i - 1])
        out[:, i] = _propagate(out[:, i - 1], accel, steer_rate, dt)
    return out
