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


def test_contacts_classified_together_match_one_at_a_time():
    """``classify_many`` (the batch form the scorer uses) gives :func:`classify`'s type for every contact."""
    from geovla_core.scoring.ego_box import ego_coords
    from geovla_core.scoring.metrics.collision import classify, classify_many
    from geovla_core.scoring.observation import Observation
    from geovla_core.scoring.scene import Track

    rng = np.random.default_rng(1)
    tracks = []
    for i in range(40):
        states = np.full((51, 5), np.nan)
        states[:, :2] = rng.normal(size=2) * 4
        states[:, 2] = rng.uniform(-3, 3)
        states[:, 3:] = rng.normal(size=2) * (i % 3)  # some objects stopped
        tracks.append(Track(f"t{i}", ("vehicle", "pedestrian", "barrier")[i % 3], 4.0, 1.8, 1.5, states))
    obs = Observation.from_tracks(tracks)
    n = 3000
    entries = rng.integers(0, len(obs.entry_track), n)
    states = np.zeros((n, 11))
    states[:, :2] = rng.normal(size=(n, 2)) * 4
    states[:, 2] = rng.uniform(-4, 4, n)
    states[:, 3] = np.where(rng.random(n) < 0.2, 0.0, rng.uniform(0, 10, n))
    coords = ego_coords(states[:, None, :3])[:, 0]
    batch = classify_many(states, coords, obs, entries)
    single = [classify(s, c, obs, int(e)) for s, c, e in zip(states, coords, entries)]
    assert batch == single
    assert len(set(single)) == 5  # every collision type occurs
