"""idm.speed_profile visits only the samples where braking back can start, with the same result as the plain
backward pass over every sample."""

import math

import numpy as np

from geovla_core.scenes.idm import IDMParams, speed_profile
from geovla_core.scenes.routing import STEP_M, LanePath


def _every_sample(path: LanePath, default_limit: float, factor: float, params: IDMParams, end_speed) -> np.ndarray:
    limit = np.where(np.isfinite(path.speed_limit), path.speed_limit, default_limit) * factor
    v = np.minimum(limit, np.sqrt(params.a_lat / np.maximum(np.abs(path.curvature), 1e-6)))
    if end_speed is not None:
        v[-1] = min(v[-1], end_speed)
    two_b_ds = 2.0 * params.b_comf * STEP_M
    vl = v.tolist()
    for k in range(len(vl) - 2, -1, -1):
        cap = math.sqrt(vl[k + 1] ** 2 + two_b_ds)
        if vl[k] > cap:
            vl[k] = cap
    return np.array(vl)


def _path(rng: np.random.Generator, k: int) -> LanePath:
    kappa = np.convolve(rng.normal(size=k) * rng.uniform(0.0, 0.08), np.ones(9) / 9, mode="same")[:k]
    kappa[rng.random(k) < 0.02] = rng.uniform(-0.3, 0.3)  # sharp kinks
    limit = np.repeat(rng.choice([np.nan, 8.3, 13.9, 22.2, 33.3], size=k // 40 + 1), 40)[:k]
    return LanePath(np.zeros((k, 2)), np.zeros(k), kappa, limit, ["a"], np.zeros(k, int))


def test_equals_the_backward_pass_over_every_sample():
    rng = np.random.default_rng(3)
    for _ in range(300):
        path = _path(rng, int(rng.integers(2, 600)))
        params = IDMParams(b_comf=float(rng.choice([2.0, 0.5, 6.0])), a_lat=float(rng.choice([2.0, 0.7])))
        for end in (0.0, None, 4.0):
            f = float(rng.uniform(0.5, 1.2))
            np.testing.assert_array_equal(speed_profile(path, 13.89, f, params, end),
                                          _every_sample(path, 13.89, f, params, end))


def test_a_tiny_braking_step_takes_the_plain_pass():
    rng = np.random.default_rng(4)
    path = _path(rng, 300)
    params = IDMParams(b_comf=1e-300)
    np.testing.assert_array_equal(speed_profile(path, 13.89, 1.0, params), _every_sample(path, 13.89, 1.0, params, 0.0))
