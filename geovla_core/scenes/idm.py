"""Intelligent Driver Model traffic along :class:`~geovla_core.scenes.routing.LanePath` paths.

Every vehicle follows its own path at arc length ``s``. Its desired speed comes from a per-path
profile: the lane's speed limit (or a default) times a personal factor, capped so lateral acceleration
``v^2 * |curvature|`` stays below a comfortable bound, and lowered ahead of curves so the vehicle can
brake into them at a comfortable deceleration. The leader of a vehicle is the nearest other vehicle
whose box centre lies within half the two widths of its path ahead (so cars merging in, crossing an
intersection or already on the same lane are all seen); of two vehicles that see each other, the one
nearer to the conflict goes first. Vectorised over vehicles x look-ahead samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .routing import STEP_M, LanePath

__all__ = ["IDMParams", "Vehicle", "speed_profile", "simulate", "Rollout"]


@dataclass(frozen=True)
class IDMParams:
    """IDM constants (Treiber et al.) plus the comfort bounds used for the speed profile."""

    a_max: float = 1.5  # m/s^2
    b_comf: float = 2.0  # m/s^2
    b_max: float = 6.0  # m/s^2, hard limit on braking
    s0: float = 2.0  # m, jam distance
    headway: float = 1.5  # s
    delta: float = 4.0
    a_lat: float = 2.0  # m/s^2, comfortable lateral acceleration for the curve speed cap
    jerk: float = 3.0  # m/s^3, limit on increasing acceleration (braking may change twice as fast)
    lookahead_m: float = 80.0


def speed_profile(path: LanePath, default_limit: float, factor: float, params: IDMParams,
                  end_speed: float | None = 0.0) -> np.ndarray:
    """Desired speed (m/s) at each path sample.

    ``min(limit * factor, sqrt(a_lat / |kappa|))``, then a backward pass so that no sample asks for
    more speed than can be braked away (at ``b_comf``) before the next one; with ``end_speed`` set the
    vehicle also plans to reach that speed at the end of the path (it stops where the map ends).
    """
    limit = np.where(np.isfinite(path.speed_limit), path.speed_limit, default_limit) * factor
    curve = np.sqrt(params.a_lat / np.maximum(np.abs(path.curvature), 1e-6))
    v = np.minimum(limit, curve)
    if end_speed is not None:
        v[-1] = min(v[-1], end_speed)
    # backward pass: v[k] <= sqrt(v[k+1]^2 + 2 b ds)
    two_b_ds = 2.0 * params.b_comf * STEP_M
    for k in range(len(v) - 2, -1, -1):
        cap = np.sqrt(v[k + 1] ** 2 + two_b_ds)
        if v[k] > cap:
            v[k] = cap
    return v


@dataclass
class Vehicle:
    """One simulated vehicle: its path, start arc length and speed, box, and desired-speed profile.

    ``ref_offset`` is how far the box centre is ahead of the point that follows the path (the ego's
    rear axle follows the path, its box centre is ``REAR_AXLE_TO_CENTER`` ahead; agents use 0).
    """

    path: LanePath
    s: float
    v: float
    length: float
    width: float
    v_des: np.ndarray
    ref_offset: float = 0.0
    a_max: float = 1.5
    headway: float = 1.5


@dataclass
class Rollout:
    """Simulated arc length ``s``, speed ``v`` and acceleration ``a``, each (steps + 1, N)."""

    s: np.ndarray
    v: np.ndarray
    a: np.ndarray
    dt: float


def simulate(vehicles: list[Vehicle], steps: int, dt: float, params: IDMParams = IDMParams()) -> Rollout:
    """Integrate IDM for all vehicles together (semi-implicit Euler on speed, trapezoid on position)."""
    n = len(vehicles)
    kmax = max(len(v.path.points) for v in vehicles)
    pts = np.full((n, kmax, 2), np.nan)
    heading = np.zeros((n, kmax))
    vdes = np.zeros((n, kmax))
    klen = np.array([len(v.path.points) for v in vehicles])
    for i, veh in enumerate(vehicles):
        k = klen[i]
        pts[i, :k] = veh.path.points
        heading[i, :k] = veh.path.heading
        vdes[i, :k] = veh.v_des
        vdes[i, k:] = 0.0
    length = np.array([v.length for v in vehicles])
    width = np.array([v.width for v in vehicles])
    ref = np.array([v.ref_offset for v in vehicles])
    a_max = np.array([v.a_max for v in vehicles])
    T = np.array([v.headway for v in vehicles])
    tol2 = (0.5 * (width[:, None] + width[None, :]) + 0.2) ** 2  # (N, N) squared lateral tolerance
    not_self = ~np.eye(n, dtype=bool)
    stride = 2  # look-ahead samples every 2 m (cars are longer than that)
    ahead = np.arange(1, int(params.lookahead_m / STEP_M) + 1, stride)
    rows = np.arange(n)

    s = np.array([v.s for v in vehicles], dtype=np.float64)
    v = np.array([v.v for v in vehicles], dtype=np.float64)
    a_prev = np.zeros(n)
    S, V, A = [s.copy()], [v.copy()], []
    for _ in range(steps):
        c_s = np.minimum(s + ref, (klen - 1) * STEP_M)
        k = np.clip(np.floor(c_s / STEP_M).astype(int), 0, klen - 2)
        f = (c_s / STEP_M - k)[:, None]
        centres = pts[rows, k] * (1 - f) + pts[rows, k + 1] * f
        h_now = heading[rows, k]
        idx = k[:, None] + ahead[None, :]  # (N, W)
        inside = idx < klen[:, None]
        idx = np.minimum(idx, klen[:, None] - 1)
        win = pts[rows[:, None], idx]  # (N, W, 2)
        dx = win[:, :, None, 0] - centres[None, None, :, 0]
        dy = win[:, :, None, 1] - centres[None, None, :, 1]
        hit = (dx * dx + dy * dy < tol2[:, None, :]) & inside[:, :, None] & not_self[:, None, :]  # (N, W, N)
        any_hit = hit.any(axis=1)  # (N, N)
        first = np.argmax(hit, axis=1)  # (N, N) first window sample hit
        along = ahead[first] * STEP_M - f  # metres from the centre of i
        gap = np.where(any_hit, along - 0.5 * (length[:, None] + length[None, :]), np.inf)
        lead = np.argmin(gap, axis=1)
        g = gap[rows, lead]
        has = np.isfinite(g)
        # two vehicles that each see the other ahead are converging on a conflict point (junction,
        # merge): the one nearer to it goes first, the other yields (else both would wait forever)
        mutual = has & has[lead] & (lead[lead] == rows)
        goes_first = mutual & ((g < g[lead]) | ((g == g[lead]) & (rows < lead)))
        has = has & ~goes_first
        g = np.where(has, g, np.inf)
        dh = h_now[lead] - heading[rows[:, None], idx][rows, first[rows, lead]]
        v_lead = np.maximum(v[lead] * np.cos(dh), 0.0)
        v0 = np.maximum(vdes[rows, np.clip(np.rint(s / STEP_M).astype(int), 0, klen - 1)], 0.0)
        ratio = (v / np.maximum(v0, 0.05)) ** params.delta
        free = np.where(v0 > 0.05, 1.0 - ratio, np.where(v > 0.05, -3.0, 0.0))  # v0 = 0: brake to a stop
        s_star = params.s0 + v * T + v * (v - v_lead) / (2.0 * np.sqrt(a_max * params.b_comf))
        inter = np.where(has, (np.maximum(s_star, 0.0) / np.maximum(g, 0.1)) ** 2, 0.0)
        acc = a_max * (free - inter)
        acc = np.clip(acc, -params.b_max, a_max)
        limited = np.clip(acc, a_prev - 2 * params.jerk * dt, a_prev + params.jerk * dt)
        acc = np.where(acc < -params.b_comf, np.minimum(acc, limited), limited)  # emergencies brake at once
        v_new = np.maximum(v + acc * dt, 0.0)
        acc = (v_new - v) / dt
        s = np.minimum(s + 0.5 * (v + v_new) * dt, (klen - 1) * STEP_M)
        v = v_new
        a_prev = acc
        S.append(s.copy())
        V.append(v.copy())
        A.append(acc.copy())
    A.append(A[-1] if A else np.zeros(n))
    return Rollout(np.array(S), np.array(V), np.array(A), dt)
