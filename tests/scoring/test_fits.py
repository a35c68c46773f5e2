"""The simulator's closed-form least-squares fits: NAVSIM's explicit normal equations, and row independence."""

import numpy as np

from geovla_core.scoring import constants as C
from geovla_core.scoring.simulation import velocity_curvature_profiles


def _poses(n_rows: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    heading = np.cumsum(rng.normal(0.0, 0.02, (n_rows, 41)), axis=1) + rng.uniform(-np.pi, np.pi, (n_rows, 1))
    speed = rng.uniform(0.0, 15.0, (n_rows, 1)) + np.cumsum(rng.normal(0.0, 0.05, (n_rows, 41)), axis=1)
    step = speed * C.DT
    xy = np.cumsum(np.stack([step * np.cos(heading), step * np.sin(heading)], axis=-1), axis=1)
    return np.concatenate([xy, heading[..., None]], axis=-1)


def _explicit(poses: np.ndarray, dt: float = C.DT) -> tuple[np.ndarray, np.ndarray]:
    """NAVSIM's formulation: the design matrices written out, ``pinv(A^T A + P) A^T y``."""
    b, n, _ = poses.shape
    m = n - 1
    diff = np.diff(poses, axis=1)
    y = diff[..., :2].reshape(b, -1)
    h = poses[:, :-1, 2]
    a = np.zeros((b, 2 * m, m))
    for i in range(m):
        a[:, 2 * i, 0], a[:, 2 * i + 1, 0] = np.cos(h[:, i]) * dt, np.sin(h[:, i]) * dt
        a[:, 2 * i, 1:i + 1] = (np.cos(h[:, i]) * dt**2)[:, None]
        a[:, 2 * i + 1, 1:i + 1] = (np.sin(h[:, i]) * dt**2)[:, None]
    band = np.zeros((m - 2, m - 1))
    band[:, 1:] = np.eye(m - 2)
    band[:, :-1] = -np.eye(m - 2)
    r = np.block([np.zeros((m - 2, 1)), band])
    at = a.transpose(0, 2, 1)
    x = np.einsum("bij,bj->bi", np.linalg.pinv(at @ a + C.JERK_PENALTY * (r.T @ r)) @ at, y)
    velocity = x[:, :1] + np.pad(np.cumsum(x[:, 1:] * dt, axis=1), [(0, 0), (1, 0)])
    ak = np.tril(np.ones((m, m)))[None] * (velocity * dt**2)[:, :, None]
    ak[:, :, 0] = velocity * dt
    q = C.CURVATURE_RATE_PENALTY * np.eye(m)
    q[0, 0] = C.INITIAL_CURVATURE_PENALTY
    heading_disp = np.arctan2(np.sin(diff[..., 2]), np.cos(diff[..., 2]))
    akt = ak.transpose(0, 2, 1)
    k = np.einsum("bij,bj->bi", np.linalg.pinv(akt @ ak + q) @ akt, heading_disp)
    return velocity, k[:, :1] + np.pad(np.cumsum(k[:, 1:] * dt, axis=1), [(0, 0), (1, 0)])


def test_closed_form_fits_equal_the_explicit_least_squares():
    poses = _poses(64)
    velocity, curvature = velocity_curvature_profiles(poses)
    ref_velocity, ref_curvature = _explicit(poses)
    np.testing.assert_allclose(velocity, ref_velocity, rtol=0, atol=1e-11)
    np.testing.assert_allclose(curvature, ref_curvature, rtol=0, atol=1e-11)


def test_fits_of_a_row_do_not_depend_on_the_other_rows():
    poses = _poses(300, seed=1)
    velocity, curvature = velocity_curvature_profiles(poses)
    for lo, hi in [(0, 1), (5, 6), (3, 130), (299, 300), (1, 4)]:
        v, k = velocity_curvature_profiles(poses[lo:hi])
        assert np.array_equal(v, velocity[lo:hi]) and np.array_equal(k, curvature[lo:hi])
