"""PDM-Closed's trajectory reaches the simulator as NAVSIM's ``pdm_score`` samples it: ``get_trajectory_as_array``
over the whole stored trajectory (NAVSIM's truncated query times, clipped to the trajectory's span, every
state column: poses, velocity, acceleration, steering angle), not its first 41 poses.

Bit for bit, on the 0.1 s grid from t0 (what NAVSIM's PDM-Closed writes: all 81 caches here) and off it: a trajectory
stored at other times keeps them in the scoring scene (``reference_time_us``), so its own states are sampled at
NAVSIM's query times, also where those fall 1 us before the grid (float truncation at epoch-sized times; putting the
states on the grid first left up to 9.4e-6 m and 9.4e-8 on the score there, docs/experiments/
2026-12-24-navsim-precision.md)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from geovla_adapter_navsim.metric_cache import iter_metric_cache
from geovla_core.scoring import PDMScorer
from geovla_core.scoring.trajectory import (
    interpolate_states,
    rear_axle_roundtrip,
    reference_proposal_states,
    sample_times_us,
)

DATA = Path(__file__).resolve().parent / "data"
REAL = DATA / "real-caches" / "navsim-raw-b" / "metric_cache"


def navsim_pdm_states(cache) -> np.ndarray:
    """NAVSIM's ``get_trajectory_as_array(metric_cache.trajectory, ...)`` on the cache's stored states."""
    linear = np.column_stack([cache.trajectory[:, :2], cache.trajectory_velocity, cache.trajectory_steering])
    return interpolate_states(cache.trajectory_time_us, linear, cache.trajectory[:, 2], cache.ego.time_us)


def simulator_input(cache) -> np.ndarray:
    scene = cache.to_scoring_scene()
    return reference_proposal_states(cache.ego, scene.reference_trajectory, scene.reference_time_us)


@pytest.fixture(scope="module")
def caches():
    return list(iter_metric_cache(REAL))[:4]


@pytest.mark.parametrize("root", ["real-caches/navsim-raw-b/metric_cache", "navsim-metric-cache/metric_cache"])
def test_caches_give_navsims_pdm_states_in_every_column(root):
    moving = 0
    for c in iter_metric_cache(DATA / root):
        ref = c.to_scoring_scene().reference_trajectory
        assert ref.shape == (len(c.trajectory), 8)  # all stored states (PDM-Closed: 51), every column
        np.testing.assert_array_equal(simulator_input(c), navsim_pdm_states(c))
        moving += bool(np.abs(c.trajectory_velocity).max() > 1.0)
    assert moving or "real-caches" in root  # the fixture caches store velocities: those columns are checked too


def _off_grid(cache, step_us: int, n: int):
    """The same motion stored at other times (t0 + k * step_us) than PDM-Closed's 0.1 s grid."""
    t = cache.ego.time_us + np.arange(n, dtype=np.int64) * step_us
    src = cache.trajectory_time_us
    x, y, heading = (np.interp(t, src, v) for v in (*cache.trajectory[:, :2].T, np.unwrap(cache.trajectory[:, 2])))
    # stored as a NAVSIM EgoState stores it: the box centre, from which the reader derives the rear axle again
    x, y = rear_axle_roundtrip(x, y, heading)
    vel = np.stack([np.interp(t, src, v) for v in cache.trajectory_velocity.T], axis=1)
    return dataclasses.replace(cache, trajectory=np.stack([x, y, heading], axis=1), trajectory_time_us=t,
                               trajectory_velocity=vel,
                               trajectory_steering=np.linspace(0.0, 0.1, n))


@pytest.mark.parametrize("step_us, n", [(70_000, 64), (130_000, 40), (100_000, 21)], ids=["finer", "coarser", "2s-only"])
def test_a_trajectory_off_the_grid_is_sampled_as_navsim_samples_it(caches, step_us, n):
    c = _off_grid(caches[0], step_us, n)  # navsim-raw-b's t0: NAVSIM's query times fall on the grid
    # the 2 s trajectory is held at its last state after 2 s, as NAVSIM's clipping of the query times holds it
    np.testing.assert_array_equal(simulator_input(c), navsim_pdm_states(c))
    result = PDMScorer().score([c.to_scoring_scene()], {c.token: {"poses": np.zeros((8, 3)), "interval_length": 0.5}})
    assert result.scenes[0].valid  # a 2 s trajectory is scored as NAVSIM scores it, not refused


@pytest.fixture(scope="module")
def truncating():
    """Fixture caches whose t0 makes some of NAVSIM's query times fall 1 us before the 0.1 s grid."""
    out = [c for c in iter_metric_cache(DATA / "navsim-metric-cache" / "metric_cache")
           if (sample_times_us(c.ego.time_us) != c.ego.time_us + np.arange(41) * 100_000).any()]
    assert out
    return out[:3]


@pytest.mark.parametrize("step_us, n", [(70_000, 64), (33_333, 130)])
def test_off_grid_with_truncated_query_times_is_sampled_exactly(truncating, step_us, n, monkeypatch):
    import geovla_core.scoring.pdms as pdms

    agent = lambda c: {c.token: {"poses": np.zeros((8, 3)), "interval_length": 0.5}}  # noqa: E731
    for c0 in truncating:
        c = _off_grid(c0, step_us, n)
        np.testing.assert_array_equal(simulator_input(c), navsim_pdm_states(c))
        ours = PDMScorer().score([c.to_scoring_scene()], agent(c)).scenes[0]
        # the scorer simulates exactly NAVSIM's sampled states: the same result as when handed them directly
        with monkeypatch.context() as m:
            m.setattr(pdms, "reference_proposal_states_many", lambda egos, refs, times=None: [navsim_pdm_states(c)])
            navsims = PDMScorer().score([c.to_scoring_scene()], agent(c)).scenes[0]
        assert ours.row() == navsims.row()


def test_reference_times_survive_json_and_worker_packing(truncating):
    import pickle

    from geovla_core.scoring.scene import scene_from_dict

    scene = _off_grid(truncating[0], 70_000, 64).to_scoring_scene()
    assert scene.reference_time_us is not None
    for back in (scene_from_dict(scene.to_dict()), pickle.loads(pickle.dumps(scene))):  # noqa: S301 - our own object
        assert np.array_equal(back.reference_time_us, scene.reference_time_us)
        assert np.array_equal(back.reference_trajectory, scene.reference_trajectory)
