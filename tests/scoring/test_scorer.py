"""The batch scorer: invalid scenes counted with reasons, unknown tokens rejected, pool and cache."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from geovla_core._builtin_plugins import BUILTIN_PLUGINS
from geovla_core.scoring import (
    PDMScorer,
    PredictionError,
    SceneFormatError,
    plugin,
    scene_from_dict,
)
from geovla_core.scoring.cache import ReferenceCache, scene_fingerprint
from geovla_core.types import Trajectory

from .conftest import constant_velocity, road_scene, track


@pytest.fixture(scope="module")
def few(navsim_scenes):
    scenes = [scene_from_dict(r["scene"]) for r in navsim_scenes[:6]]
    preds = {s.token: {"poses": s.agent_trajectory.tolist(), "interval_length": 0.5} for s in scenes}
    return scenes, preds, [r["navsim"]["score"] for r in navsim_scenes[:6]]


def test_registered_as_builtin_scorers():
    # the hook itself (loading every installed plugin through get_registry takes seconds, so the
    # registry lookup is exercised by the CLI test)
    assert "geovla_core.scoring.plugin" in BUILTIN_PLUGINS
    got = {}
    plugin.geovla_register_scorers(register=lambda name, factory, description="": got.setdefault(name, factory))
    assert isinstance(got["pdms"](workers=1), PDMScorer)
    assert got["openloop"]().name == "openloop"


def test_bad_predictions_are_counted_invalid_with_the_reason(few):
    scenes, preds, expected = few
    t = [s.token for s in scenes]
    bad = dict(preds)
    bad[t[0]] = {"poses": [[float("nan"), 0, 0]] * 8, "interval_length": 0.5}
    bad[t[1]] = {"poses": [[1.0, 0.0]] * 8, "interval_length": 0.5}
    bad[t[2]] = {"poses": preds[t[2]]["poses"][:6], "interval_length": 0.5}  # 3 s horizon
    bad[t[3]] = {"poses": preds[t[3]]["poses"], "interval_length": -0.5}
    del bad[t[4]]
    result = PDMScorer().score(scenes, bad)
    summary = result.summary()
    assert summary["n_scenes"] == 6 and summary["n_invalid"] == 5 and summary["n_valid"] == 1
    reasons = dict(summary["invalid"])
    assert "non-finite" in reasons[t[0]]
    assert "shape" in reasons[t[1]]
    assert "shorter than the 4 s" in reasons[t[2]]
    assert "interval" in reasons[t[3]]
    assert reasons[t[4]] == "no prediction for this scene"
    assert summary["score"] == pytest.approx(expected[5])  # the mean covers the valid scene only
    assert math.isnan(result.by_token()[t[0]].score)


def test_unknown_scene_tokens_are_an_error(few):
    scenes, preds, _ = few
    with pytest.raises(PredictionError, match="unknown scene tokens"):
        PDMScorer().score(scenes, {**preds, "no-such-scene": preds[scenes[0].token]})


def test_pdms_is_the_mean_of_per_scene_scores_and_csv(few, tmp_path):
    scenes, preds, expected = few
    result = PDMScorer().score(scenes, preds)
    assert result.pdms == pytest.approx(np.mean(expected), abs=1e-12)
    s = result.summary()
    formula_on_means = s["nc"] * s["dac"] * (5 * s["ep"] + 5 * s["ttc"] + 2 * s["comfort"]) / 12
    assert result.pdms != pytest.approx(formula_on_means)  # per-scene mean, not the formula on means
    out = tmp_path / "scenes.csv"
    result.to_csv(out)
    lines = out.read_text().splitlines()
    assert lines[0].startswith("token,valid,nc,dac") and len(lines) == 7
    table = result.table().splitlines()
    assert table[0].split() == ["NC", "DAC", "TTC", "C", "EP", "PDMS"]
    assert table[1].split()[-1] == f"{100 * np.mean(expected):.1f}"


def test_trajectory_objects_and_arrays_are_accepted(few):
    scenes, preds, expected = few
    s = scenes[0]
    as_traj = PDMScorer().score_scene(s, Trajectory(np.array(preds[s.token]["poses"]), 0.5))
    as_array = PDMScorer().score_scene(s, np.array(preds[s.token]["poses"]))
    assert as_traj.score == pytest.approx(expected[0]) and as_array.score == pytest.approx(expected[0])
    # another sampling of the same path is legal: NAVSIM reads the trajectory's own interval
    fine = constant_velocity(10.0, n=40, dt=0.1)
    assert PDMScorer().score_scene(road_scene(), fine).valid


def test_process_pool_and_disk_cache_give_identical_results(few, tmp_path):
    scenes, preds, _ = few
    base = PDMScorer().score(scenes, preds)
    pooled = PDMScorer(workers=2, chunk_size=3, cache_dir=tmp_path).score(scenes, preds)
    assert len(list(tmp_path.glob("*.npz"))) == 6
    cached = PDMScorer(cache_dir=tmp_path).score(scenes, preds)
    for a, b, c in zip(base.scenes, pooled.scenes, cached.scenes):
        assert a.token == b.token == c.token
        assert a.score == b.score == c.score and a.ep == b.ep == c.ep


def test_cache_is_invalidated_by_a_changed_scene(tmp_path):
    scene = road_scene(tracks=(track("lead", "vehicle", 30.0, 0.0, 5.0),))
    cache = ReferenceCache(tmp_path)
    fp = scene_fingerprint(scene)
    cache.put(scene.token, fp, {"x": np.arange(3.0)})
    assert cache.get(scene.token, fp)["x"].tolist() == [0.0, 1.0, 2.0]
    moved = dataclasses.replace(scene, tracks=(track("lead", "vehicle", 31.0, 0.0, 5.0),))
    assert scene_fingerprint(moved) != fp and cache.get(moved.token, scene_fingerprint(moved)) is None
    (tmp_path / next(tmp_path.glob("*.npz")).name).write_bytes(b"garbage")
    assert cache.get(scene.token, fp) is None  # unreadable files are recomputed, never trusted


def test_malformed_scene_records_name_the_field(navsim_scenes):
    rec = dict(navsim_scenes[0]["scene"])
    rec["tracks"] = [{"track_token": "x", "type": "spaceship", "length": 1, "width": 1, "states": [None] * 51}]
    with pytest.raises(SceneFormatError, match=r"tracks\[0\] \(x\)\.type"):
        scene_from_dict(rec, where="scenes.jsonl:1")
    rec = dict(navsim_scenes[0]["scene"])
    rec["ego"] = {**rec["ego"], "vx": float("inf")}
    with pytest.raises(SceneFormatError, match=r"scenes.jsonl:3 \(s1_000_reverse_intersection\)\.ego\.vx"):
        scene_from_dict(rec, where="scenes.jsonl:3")
