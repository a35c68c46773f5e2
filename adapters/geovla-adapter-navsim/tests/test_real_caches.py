"""Metric caches made by NAVSIM's own run_metric_caching (real PDM-Closed, 51-state trajectories,
observations interpolated from 2 Hz logs): read and scored, NAVSIM's constant-velocity scores come out."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from geovla_adapter_navsim.metric_cache import iter_metric_cache
from geovla_core import Trajectory
from geovla_core.scoring import PDMScorer
from geovla_core.scoring.cache import scene_fingerprint

REAL = Path(__file__).resolve().parent / "data" / "real-caches"
METRICS = {"nc": "no_at_fault_collisions", "dac": "drivable_area_compliance", "ttc": "time_to_collision_within_bound",
           "comfort": "comfort", "ep": "ego_progress", "score": "score"}


def _constant_velocity(cache) -> Trajectory:
    """NAVSIM's ConstantVelocityAgent: 8 float32 poses (k * 0.5 s * |v|, 0, 0) from the current ego speed."""
    speed = (cache.ego.vx ** 2 + cache.ego.vy ** 2) ** 0.5
    poses = np.array([[(k + 1) * 0.5 * speed, 0.0, 0.0] for k in range(8)], dtype=np.float32)
    return Trajectory(poses.astype(np.float64), interval_s=0.5)


@pytest.mark.parametrize("name, n", [("navsim-raw", 1), ("navsim-raw-b", 20)])
def test_real_caches_score_like_navsim(name: str, n: int):
    caches = list(iter_metric_cache(REAL / name / "metric_cache"))
    assert len(caches) == n
    for c in caches:  # PDM-Closed's output as the real processor stores it: 51 states, 0..5 s
        assert c.trajectory.shape == (51, 3)
        assert np.array_equal(c.trajectory_time_us - c.ego.time_us, np.arange(51) * 100_000)
        assert len(c.observation_tokens) == 51
    scenes = [c.to_scoring_scene() for c in caches]
    result = PDMScorer().score(scenes, {c.token: _constant_velocity(c) for c in caches})
    navsim = {r["token"]: r for r in csv.DictReader(open(REAL / name / "scores.csv"))
              if r["agent"] == "constant_velocity_agent" and r["token"] != "average"}
    assert set(navsim) == {c.token for c in caches}
    for s in result.scenes:
        assert s.valid, s.reason
        for ours, theirs in METRICS.items():
            # measured: max 1.1e-16 (5 values one ULP off on navsim-raw-b); 1e-9 as in test_metric_cache
            assert getattr(s, ours) == pytest.approx(float(navsim[s.token][theirs]), abs=1e-9), (s.token, ours)


def test_reading_in_worker_processes_gives_the_same_scenes():
    from geovla_adapter_navsim.metric_cache import load_metric_cache

    root = REAL / "navsim-raw-b" / "metric_cache"
    one, two = load_metric_cache(root), load_metric_cache(root, workers=2)
    assert [s.token for s in one] == [s.token for s in two] and len(one) == 20
    for a, b in zip(one, two):
        assert a.ego == b.ego and np.array_equal(a.reference_trajectory, b.reference_trajectory)
        assert scene_fingerprint(a) == scene_fingerprint(b)  # every scoring input (track sizes, reference times)
        assert [t.token for t in a.tracks] == [t.token for t in b.tracks]
        assert all(np.array_equal(x.states, y.states, equal_nan=True) for x, y in zip(a.tracks, b.tracks))
