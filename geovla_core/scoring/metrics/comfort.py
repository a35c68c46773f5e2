"""C, comfort (0 / 1): six bounds on Savitzky-Golay filtered signals, strict, at all 41 steps.

Reproduces ``pdm_comfort_metrics.py`` (quirk 7): accelerations are one order-2 fit over a window equal to
the number of states (41); jerk smooths the acceleration with the EVEN default window 8 before a window-41
derivative; yaw rate and yaw acceleration use window 5 because NAVSIM passes ``window_length`` to
``_extract_ego_yaw_rate`` but never forwards it to ``_approximate_derivatives`` -- that quirk is kept on
purpose. Every signal is rounded to 8 decimals before the strict comparison.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.signal import savgol_filter

from .. import constants as C

TERMS = ("lon_acceleration", "lat_acceleration", "jerk_magnitude", "lon_jerk", "yaw_acceleration", "yaw_rate")
BOUNDS = {  # (lower, upper), strict
    "lon_acceleration": (C.MIN_LON_ACCEL, C.MAX_LON_ACCEL),
    "lat_acceleration": (-C.MAX_ABS_LAT_ACCEL, C.MAX_ABS_LAT_ACCEL),
    "jerk_magnitude": (-C.MAX_ABS_MAG_JERK, C.MAX_ABS_MAG_JERK),
    "lon_jerk": (-C.MAX_ABS_LON_JERK, C.MAX_ABS_LON_JERK),
    "yaw_acceleration": (-C.MAX_ABS_YAW_ACCEL, C.MAX_ABS_YAW_ACCEL),
    "yaw_rate": (-C.MAX_ABS_YAW_RATE, C.MAX_ABS_YAW_RATE),
}
_DECIMALS = 8
_SMOOTH_WINDOW = 8  # NAVSIM's default acceleration window inside the jerk computation
_YAW_WINDOW = 5  # _approximate_derivatives' default, the window actually used for yaw terms
# Fast path: savgol_filter (mode "interp") is linear in the signal, so it is applied as a cached matrix.
# Its rounding differs from scipy's convolution by ~1e-15; rows whose signals come within this margin of a
# bound are recomputed with scipy itself so the strict comparisons never differ from NAVSIM's.
_EXACT_MARGIN = 1e-5


@lru_cache(maxsize=64)
def _savgol_matrix(n: int, window: int, poly: int, deriv: int, delta: float) -> np.ndarray:
    m = savgol_filter(np.eye(n), polyorder=poly, window_length=window, deriv=deriv, delta=delta, axis=0)
    m.setflags(write=False)
    return m


def _savgol(y: np.ndarray, window: int, poly: int, deriv: int = 0, delta: float = 1.0,
            exact: bool = True) -> np.ndarray:
    if exact:
        return savgol_filter(y, polyorder=poly, window_length=window, deriv=deriv, delta=delta, axis=-1)
    return y @ _savgol_matrix(y.shape[-1], window, poly, deriv, float(delta)).T


def _smooth(signal: np.ndarray, window: int, exact: bool) -> np.ndarray:
    out = _savgol(signal, min(window, signal.shape[-1]), 2, exact=exact)
    return np.round(out, decimals=_DECIMALS)


def _derivative(y: np.ndarray, dx: float, window: int, poly: int, deriv: int, exact: bool) -> np.ndarray:
    window = min(window, y.shape[-1])
    if not poly < window:
        raise ValueError(f"{poly} < {window} does not hold!")
    return _savgol(y, window, poly, deriv, dx, exact=exact)


def _unwrap(headings: np.ndarray) -> np.ndarray:
    adjustments = np.zeros_like(headings)
    adjustments[..., 1:] = np.cumsum(np.round(np.diff(headings, axis=-1) / (2.0 * np.pi)), axis=-1)
    return headings - 2.0 * np.pi * adjustments


def comfort_signals(states: np.ndarray, time_s: np.ndarray | None = None, exact: bool = True
                    ) -> dict[str, np.ndarray]:
    """The six filtered ``(B, T)`` signals NAVSIM compares with its bounds; ``states`` is ``(B, T, >=7)``
    ``[x, y, heading, vx, vy, ax, ay, ...]``. ``exact=False`` uses the matrix form (rounding-level
    differences)."""
    states = np.asarray(states, dtype=np.float64)
    n = states.shape[1]
    if time_s is None:
        time_s = np.arange(n, dtype=np.float64) * C.DT
    dx_all = np.diff(time_s)
    if not (dx_all > 0).all():
        raise ValueError("comfort: time stamps must increase strictly")
    dx = dx_all.mean()
    ax, ay = states[..., 5], states[..., 6]
    heading = _unwrap(states[..., 2])
    ex = exact
    return {
        "lon_acceleration": _smooth(ax, n, ex),
        "lat_acceleration": _smooth(ay, n, ex),
        "jerk_magnitude": np.round(_derivative(_smooth(np.hypot(ax, ay), _SMOOTH_WINDOW, ex), dx, n, 2, 1, ex),
                                   _DECIMALS),
        "lon_jerk": np.round(_derivative(_smooth(ax, _SMOOTH_WINDOW, ex), dx, n, 2, 1, ex), _DECIMALS),
        "yaw_acceleration": np.round(_derivative(heading, dx, _YAW_WINDOW, 3, 2, ex), _DECIMALS),
        "yaw_rate": np.round(_derivative(heading, dx, _YAW_WINDOW, 2, 1, ex), _DECIMALS),
    }


def comfort_terms(states: np.ndarray, time_s: np.ndarray | None = None) -> np.ndarray:
    """``(B, 6)`` bool, one column per :data:`TERMS` entry: the signal is within its bounds at every step."""
    states = np.asarray(states, dtype=np.float64)
    signals = comfort_signals(states, time_s, exact=False)
    near = np.zeros(states.shape[0], dtype=bool)
    for name in TERMS:
        lo, hi = BOUNDS[name]
        s = signals[name]
        near |= ((np.abs(s - lo) < _EXACT_MARGIN) | (np.abs(s - hi) < _EXACT_MARGIN)).any(axis=-1)
    if near.any():
        exact = comfort_signals(states[near], time_s, exact=True)
        for name in TERMS:
            signals[name][near] = exact[name]
    return np.stack([_within(signals[name], *BOUNDS[name]) for name in TERMS], axis=-1)


def _within(signal: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return np.all((signal > lo) & (signal < hi), axis=-1)
