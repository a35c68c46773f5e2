"""Intelligent Driver Model traffic along :class:`~geovla_core.scenes.routing.LanePath` paths.

Every vehicle follows its own path at arc length ``s``. Its desired speed comes from a per-path
profile: the lane's speed limit (or a default) times a personal factor, capped so lateral acceleration
``v^2 * |curvature|`` stays below a comfortable bound, and lowered ahead of curves so the vehicle can
brake into them at a comfortable deceleration. The leader of a vehicle is the nearest other vehicle
whose box centre lies within half the two widths of its path ahead (so cars merging in, crossing an
intersection or already on the same lane are all seen); of two vehicles that see each other, the one
nearer to the conflict goes first. Vectorised over vehicles x look-ahead samples, and with
:func:`simulate_many` over several independent scenes at once (vehicles of different scenes never
interact; every scene's rollout equals its own :func:`simulate` bit for bit).
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np

from .routing import STEP_M, LanePath

__all__ = ["IDMParams", "Vehicle", "speed_profile", "simulate", "simulate_many", "Rollout"]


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
    vl = v.tolist()  # Python floats: ``x ** 2`` and math.sqrt are the same libm calls as numpy's scalars
    # 2**-50 of v**2 is 4 ulps (x ** 2 rounds by half of one), so sqrt(v**2 + two_b_ds) >= v holds in floats
    if two_b_ds * 2.0 ** 50 > float(np.abs(v).max()) ** 2:
        # a sample no faster than its successor keeps its speed when the successor does (its cap exceeds
        # the successor's speed), so capping can start only where the speed drops
        stop = len(vl) - 1
        for k in np.flatnonzero(v[:-1] > v[1:])[::-1].tolist():
            if k < stop:
                stop = _capped_run(vl, k, two_b_ds)
    else:  # a step too small for that argument: every sample
        for k in range(len(vl) - 2, -1, -1):
            cap = math.sqrt(vl[k + 1] ** 2 + two_b_ds)
            if vl[k] > cap:
                vl[k] = cap
    return np.array(vl, dtype=np.float64)


def _capped_run(vl: list[float], k: int, two_b_ds: float) -> int:
    """Cap ``vl[k]``, ``vl[k - 1]``, ... at ``sqrt(vl[k + 1] ** 2 + two_b_ds)`` while they exceed it; the
    index of the first sample that does not (-1 when all did)."""
    while k >= 0:
        cap = math.sqrt(vl[k + 1] ** 2 + two_b_ds)
        if not vl[k] > cap:
            return k
        vl[k] = cap
        k -= 1
    return -1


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
    return simulate_many([vehicles], steps, dt, params)[0]


def simulate_many(groups: list[list[Vehicle]], steps: int, dt: float, params: IDMParams = IDMParams()) -> list[Rollout]:
    """:func:`simulate` for several independent groups of vehicles (one per scene) in one pass.

    The vehicles of all groups are laid out flat; the leader search runs over the ordered pairs
    ``(i, j)``, ``i != j``, of each group only, so the work grows with the pairs, not with the square of
    all vehicles, and every group's rollout is bit-identical to simulating it alone.
    """
    if not groups or any(len(g) == 0 for g in groups):
        raise ValueError("simulate_many needs at least one vehicle in every group")
    vehicles = [veh for g in groups for veh in g]
    sizes = np.array([len(g) for g in groups])
    first_of = np.repeat(np.cumsum(sizes) - sizes, sizes)  # flat index of each vehicle's group's first vehicle
    n = len(vehicles)
    rows = np.arange(n)
    klen = np.array([len(v.path.points) for v in vehicles])
    off = np.cumsum(klen) - klen  # every path's samples, concatenated
    pts = np.concatenate([v.path.points for v in vehicles]).astype(np.float64, copy=False)
    heading = np.concatenate([v.path.heading for v in vehicles]).astype(np.float64, copy=False)
    vdes = np.concatenate([np.asarray(v.v_des, dtype=np.float64)[: len(v.path.points)] for v in vehicles])
    length = np.array([v.length for v in vehicles])
    width = np.array([v.width for v in vehicles])
    ref = np.array([v.ref_offset for v in vehicles])
    a_max = np.array([v.a_max for v in vehicles])
    T = np.array([v.headway for v in vehicles])
    # ordered pairs (i, j) of the same group, i != j, sorted by i then j (the order argmin scans)
    pi_list, pj_list = [], []
    for g0, m in zip(np.cumsum(sizes) - sizes, sizes):
        ii, jj = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
        keep = ii != jj
        pi_list.append(g0 + ii[keep])
        pj_list.append(g0 + jj[keep])
    pi, pj = np.concatenate(pi_list).astype(int), np.concatenate(pj_list).astype(int)
    n_pairs = np.bincount(pi, minlength=n)
    has_pairs = n_pairs > 0
    starts = (np.cumsum(n_pairs) - n_pairs)[has_pairs]
    tol2 = (0.5 * (width[pi] + width[pj]) + 0.2) ** 2  # squared lateral tolerance per pair
    half_len = 0.5 * (length[pi] + length[pj])
    reach = np.sqrt(tol2) + 1e-6  # beyond this in x or y, d^2 < tol2 is impossible (margin >> rounding)
    stride = 2  # look-ahead samples every 2 m (cars are longer than that)
    ahead = np.arange(1, int(params.lookahead_m / STEP_M) + 1, stride)

    s = np.array([v.s for v in vehicles], dtype=np.float64)
    v = np.array([v.v for v in vehicles], dtype=np.float64)
    a_prev = np.zeros(n)
    S, V, A = [s.copy()], [v.copy()], []
    end_s = (klen - 1) * STEP_M
    for _ in range(steps):
        c_s = np.minimum(s + ref, end_s)
        k = np.clip(np.floor(c_s / STEP_M).astype(int), 0, klen - 2)
        f = c_s / STEP_M - k
        fc = f[:, None]
        centres = pts[off + k] * (1 - fc) + pts[off + k + 1] * fc
        h_now = heading[off + k]
        idx = k[:, None] + ahead[None, :]  # (N, W)
        inside = idx < klen[:, None]
        idx = np.minimum(idx, klen[:, None] - 1)
        gidx = off[:, None] + idx
        wx, wy = pts[gidx, 0], pts[gidx, 1]  # (N, W) window samples ahead of each vehicle
        # only pairs whose centre j lies in the (tolerance-grown) bounding box of i's window can hit
        cx, cy = centres[pj, 0], centres[pj, 1]
        near = np.flatnonzero((cx >= wx.min(axis=1)[pi] - reach) & (cx <= wx.max(axis=1)[pi] + reach)
                              & (cy >= wy.min(axis=1)[pi] - reach) & (cy <= wy.max(axis=1)[pi] + reach))
        qi = pi[near]
        dx = wx[qi] - cx[near, None]  # (P', W)
        dy = wy[qi] - cy[near, None]
        hit = (dx * dx + dy * dy < tol2[near, None]) & inside[qi]
        any_hit = np.zeros(len(pi), dtype=bool)
        first = np.zeros(len(pi), dtype=int)
        any_hit[near] = hit.any(axis=1)
        first[near] = np.argmax(hit, axis=1)  # first window sample hit, per pair
        along = ahead[first] * STEP_M - f[pi]  # metres from the centre of i
        gap = np.where(any_hit, along - half_len, np.inf)
        # per vehicle: the first pair (lowest j) of smallest gap, as argmin over j would pick it
        g = np.full(n, np.inf)
        if len(starts):
            g[has_pairs] = np.minimum.reduceat(gap, starts)
        is_min = gap == g[pi]
        sel = np.zeros(n, dtype=int)
        cand = np.flatnonzero(is_min)
        ci, first_c = np.unique(pi[cand], return_index=True)
        sel[ci] = cand[first_c]
        has = np.isfinite(g)
        lead = first_of.copy()  # without a leader: any index of the group (argmin's 0), its terms are masked
        lead[has] = pj[sel[has]]
        first_lead = np.zeros(n, dtype=int)
        first_lead[has] = first[sel[has]]
        # two vehicles that each see the other ahead are converging on a conflict point (junction,
        # merge): the one nearer to it goes first, the other yields (else both would wait forever)
        mutual = has & has[lead] & (lead[lead] == rows)
        goes_first = mutual & ((g < g[lead]) | ((g == g[lead]) & (rows < lead)))
        has = has & ~goes_first
        g = np.where(has, g, np.inf)
        dh = h_now[lead] - heading[gidx[rows, first_lead]]
        v_lead = np.maximum(v[lead] * np.cos(dh), 0.0)
        v0 = np.maximum(vdes[off + np.clip(np.rint(s / STEP_M).astype(int), 0, klen - 1)], 0.0)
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
        s = np.minimum(s + 0.5 * (v + v_new) * dt, end_s)
        v = v_new
        a_prev = acc
        S.append(s.copy())
        V.append(v.copy())
        A.append(acc.copy())
    A.append(A[-1] if A else np.zeros(n))
    S_all, V_all, A_all = np.array(S), np.array(V), np.array(A)
    out = []
    for g0, m in zip(np.cumsum(sizes) - sizes, sizes):
        cols = slice(g0, g0 + m)
        out.append(Rollout(S_all[:, cols].copy(), V_all[:, cols].copy(), A_all[:, cols].copy(), dt))
    return out
