"""One bad prediction costs exactly one invalid scene, whatever the chunk size (issue 18, item 5).

Scenes are scored in batches across a chunk; a prediction that makes a batch stage fail (an extreme but
finite trajectory, a failing GEOS call) must make its own scene invalid and leave every other scene's
scores exactly as when it is scored alone.
"""

from __future__ import annotations


import numpy as np
import pytest

from geovla_core.scoring import PDMScorer
from geovla_core.scoring import engine

METRICS = ("nc", "dac", "ddc", "ttc", "comfort", "ep", "score")


@pytest.fixture(scope="module")
def seventy(repeated_navsim):
    scenes, preds = repeated_navsim(70)
    clean = {s.token: s for s in PDMScorer(chunk_size=1).score(scenes, preds).scenes}
    return scenes, preds, clean


def _extreme(poses: list, scale: float, only_last: bool = False) -> list:
    arr = np.asarray(poses, dtype=np.float64).copy()
    if only_last:
        arr[-1, :2] = scale
    else:
        arr[:, :2] = scale * np.sign(arr[:, :2] + 0.5)
    return arr.tolist()


@pytest.mark.parametrize("chunk_size", [1, 7, 32, 64, 100])
def test_extreme_finite_trajectories_cost_only_their_scenes(seventy, chunk_size):
    scenes, preds, clean = seventy
    bad_tokens = [scenes[i].token for i in (3, 40, 41, 66)]
    bad = dict(preds)
    bad[bad_tokens[0]] = {"poses": _extreme(preds[bad_tokens[0]]["poses"], 1e200), "interval_length": 0.5}
    bad[bad_tokens[1]] = {"poses": _extreme(preds[bad_tokens[1]]["poses"], 1e300), "interval_length": 0.5}
    bad[bad_tokens[2]] = {"poses": _extreme(preds[bad_tokens[2]]["poses"], 1e200, only_last=True),
                          "interval_length": 0.5}
    bad[bad_tokens[3]] = {"poses": _extreme(preds[bad_tokens[3]]["poses"], 1e154), "interval_length": 0.5}
    result = PDMScorer(chunk_size=chunk_size).score(scenes, bad)
    invalid = {s.token: s.reason for s in result.scenes if not s.valid}
    assert set(invalid) <= set(bad_tokens), invalid
    assert len(result.scenes) == len(scenes)
    for s in result.scenes:
        if s.valid:
            for k in METRICS:
                assert getattr(s, k) == getattr(clean[s.token], k), (s.token, k)
    # the first three cannot be simulated (non-finite states); the scorer says why, in one line
    for t in bad_tokens[:3]:
        assert t in invalid and "\n" not in invalid[t] and invalid[t], invalid


@pytest.mark.parametrize("chunk_size", [1, 16, 70])
def test_a_failing_batch_stage_is_pinned_on_its_scene(seventy, monkeypatch, chunk_size):
    """Any exception inside the batched metrics (here injected for one scene's objects) invalidates
    exactly that scene."""
    scenes, preds, clean = seventy
    victim = scenes[25]
    real = engine.merge_observations

    def flaky(observations):  # the batched collision / TTC stage fails whenever the victim's objects are in it
        if any(o is victim_obs[0] for o in observations):
            raise RuntimeError("injected GEOS failure")
        return real(observations)

    victim_obs = [None]
    real_build = engine.PreparedScene.build_many

    def build_many(scenes):
        built = real_build(scenes)
        for s, p in zip(scenes, built):
            if s.token == victim.token:
                victim_obs[0] = p.observation
        return built

    monkeypatch.setattr(engine, "merge_observations", flaky)
    monkeypatch.setattr(engine.PreparedScene, "build_many", staticmethod(build_many))
    result = PDMScorer(chunk_size=chunk_size).score(scenes, preds)
    invalid = {s.token: s.reason for s in result.scenes if not s.valid}
    assert invalid == {victim.token: "RuntimeError: injected GEOS failure"}
    for s in result.scenes:
        if s.valid:
            assert s.score == clean[s.token].score
