"""NAVSIM-built geovla scenes score as NAVSIM scores them: NAVSIM's human and constant-velocity agents on the raw
NAVSIM scenes (navsim-raw: 1, navsim-raw-b: 20) through the generic scene -> scoring conversion
(``geovla_core.scoring.from_scene``), in memory and through a stored scene dataset, against NAVSIM's ``scores.csv``.

The scene keeps NAVSIM's own inputs bit for bit (ego pose through pyquaternion's yaw, float32 ego velocity and
acceleration as NAVSIM's ``EgoStatus``, the future through ``convert_absolute_to_relative_se2_array``, the metric
cache's interpolated observation) and a dataset from ``geovla scenes build --source navsim`` stores them at full
precision, so every metric equals, bit for bit, what the scorer gives on the metric caches rebuilt from the same raw
files (``raw_metric_cache``, whose inputs equal NAVSIM's own caches). That path, and the scorer on NAVSIM's own
metric-cache pickles, differ from ``scores.csv`` by at most 1.1e-16 (one unit in the last place) on EP and the score
of some scenes: the scorer's floating point, not the scenes (docs/experiments/2026-12-24-navsim-precision.md)."""

from __future__ import annotations

import csv
import json
from functools import lru_cache

import numpy as np
import pytest

from geovla_core.cli.main import main
from geovla_core.scoring import load_scenes
from geovla_core.scoring.from_scene import scoring_scene
from geovla_plugin_nuplan.navsim_scenes import iter_navsim_scenes
from navsim_precision_report import COLUMNS, DATA, SETS, navsim_scores, raw_cache_scenes, scores

ULP = 1.2e-16  # one unit in the last place of a score in [0.5, 1)


@lru_cache(maxsize=None)
def raw_scores(name: str):
    return scores(raw_cache_scenes(name))


@lru_cache(maxsize=None)
def stored(name: str, root: str):
    out = f"{root}/{name}"
    assert main(["scenes", "build", "--source", "navsim", "--data", str(DATA / name), "--split", "synthetic",
                 "--out", out]) == 0
    return out


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return str(tmp_path_factory.mktemp("navsim-scenes"))


def _check(name: str, got: dict) -> None:
    """Every metric bit-equal to the rebuilt metric caches' and within one ULP of NAVSIM's (exact on navsim-raw)."""
    ref, raw = navsim_scores(name), raw_scores(name)
    for agent, per in got.items():
        assert sorted(per) == sorted(raw[agent]) and len(per) == (1 if name == "navsim-raw" else 20)
        for token, values in per.items():
            for m in COLUMNS:
                assert values[m] == raw[agent][token][m], (agent, token, m)
                assert abs(values[m] - ref[(agent, token)][m]) <= (0.0 if name == "navsim-raw" else ULP), \
                    (agent, token, m)


@pytest.mark.parametrize("name", SETS)
def test_navsim_scenes_in_memory_score_as_navsim(name):
    _check(name, scores([scoring_scene(r.scene) for r in iter_navsim_scenes(DATA / name, "synthetic")]))


@pytest.mark.parametrize("name", SETS)
def test_stored_navsim_scenes_read_back_to_the_same_scoring_inputs(name, root):
    out = stored(name, root)
    assert json.loads(open(f"{out}/manifest.json").read())["floats"] == "exact"
    memory = {s.token: s for s in (scoring_scene(r.scene) for r in iter_navsim_scenes(DATA / name, "synthetic"))}
    back = load_scenes(out)
    assert sorted(s.token for s in back) == sorted(memory)
    for b in back:
        a = memory[b.token]
        assert a.ego == b.ego and np.float32(b.ego.vx) == b.ego.vx  # NAVSIM's float32 ego velocity, exactly
        assert np.array_equal(a.expert_trajectory, b.expert_trajectory) and np.array_equal(a.centerline, b.centerline)
        assert a.route_lane_ids == b.route_lane_ids and a.speed_limit_mps == b.speed_limit_mps
        assert [(t.token, t.type, t.length, t.width) for t in a.tracks] == \
               [(t.token, t.type, t.length, t.width) for t in b.tracks]
        assert all(np.array_equal(s.states, t.states, equal_nan=True) for s, t in zip(a.tracks, b.tracks))
    _check(name, scores(back))


@pytest.mark.parametrize("name", SETS)
def test_geovla_evaluate_scenes_human_on_stored_navsim_scenes(name, root, tmp_path):
    out, per_scene = stored(name, root), tmp_path / "human.csv"
    assert main(["evaluate", "--scenes", out, "--human", "--csv", str(per_scene)]) == 0
    with open(per_scene, newline="") as f:
        rows = list(csv.DictReader(f))
    assert all(r["valid"] == "1" for r in rows)
    _check(name, {"human_agent": {r["token"]: {m: float(r[m]) for m in COLUMNS} for r in rows}})
