"""The vectorised relative angle is bit-identical to nuplan's scalar one (the NaN cases included)."""

from __future__ import annotations

import numpy as np

from geovla_core.scoring.metrics.relation import relative_angle, relative_angles


def test_relative_angles_match_the_scalar_form_bit_for_bit():
    rng = np.random.default_rng(0)
    n = 20000
    ex, ey, eh = rng.normal(size=n) * 100, rng.normal(size=n) * 100, rng.uniform(-4, 4, n)
    ax, ay = ex + rng.normal(size=n) * 20, ey + rng.normal(size=n) * 20
    k = n // 4  # objects exactly ahead of / behind the ego: where unclipped arccos gives NaN
    d, sign = rng.uniform(0.5, 60, k), np.where(rng.random(k) < 0.5, 1.0, -1.0)
    ax[:k], ay[:k] = ex[:k] + sign * d * np.cos(eh[:k]), ey[:k] + sign * d * np.sin(eh[:k])
    ax[k], ay[k] = ex[k], ey[k]  # the object at the ego position: 0 / 0
    vec = relative_angles(ex, ey, eh, ax, ay)
    scalar = np.array([relative_angle(*t) for t in zip(ex, ey, eh, ax, ay)])
    assert np.isnan(scalar).sum() > 50
    assert ((vec == scalar) | (np.isnan(vec) & np.isnan(scalar))).all()
