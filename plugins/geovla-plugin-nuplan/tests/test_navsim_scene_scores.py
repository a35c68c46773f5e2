"""NAVSIM-built geovla scenes score as NAVSIM scores them: the human agent on the 20 navsim-raw-b scenes through
the generic scene -> scoring conversion (``geovla_core.scoring.from_scene``), against NAVSIM's ``scores.csv``.

In memory every metric is within 1e-7 (measured: 6e-9 on the score; the scene keeps the log's float64 ego velocity
and acceleration, NAVSIM's metric cache holds them as float32). Through a stored scene dataset the scores move
by at most 5e-5 (measured: 1.9e-5): ``Scene.to_dict`` keeps poses to 0.1 mm / 1e-4 rad and the route
centreline to 1 mm."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from geovla_core.cli.main import main
from geovla_core.scoring import PDMScorer
from geovla_core.scoring.from_scene import human_predictions, scoring_scene
from geovla_plugin_nuplan.navsim_scenes import iter_navsim_scenes

DATA = Path(__file__).resolve().parent / "data" / "navsim-raw-b"
COLUMNS = {"nc": "no_at_fault_collisions", "dac": "drivable_area_compliance", "ep": "ego_progress",
           "ttc": "time_to_collision_within_bound", "comfort": "comfort", "ddc": "driving_direction_compliance",
           "score": "score"}


def _navsim_human() -> dict[str, dict[str, str]]:
    with open(DATA / "scores.csv", newline="") as f:
        return {r["token"]: r for r in csv.DictReader(f) if r["agent"] == "human_agent" and r["token"] != "average"}


def test_the_conversion_of_navsim_scenes_scores_the_human_as_navsim():
    ref = _navsim_human()
    scenes = [scoring_scene(r.scene) for r in iter_navsim_scenes(DATA, "synthetic")]
    result = PDMScorer().score(scenes, human_predictions(scenes))
    assert sorted(s.token for s in result.scenes) == sorted(ref) and len(ref) == 20
    for s in result.scenes:
        for attr, col in COLUMNS.items():
            assert getattr(s, attr) == pytest.approx(float(ref[s.token][col]), abs=1e-7), (s.token, attr)


def test_geovla_evaluate_scenes_human_on_built_navsim_scenes(tmp_path):
    scenes, out = tmp_path / "scenes", tmp_path / "human.csv"
    assert main(["scenes", "build", "--source", "navsim", "--data", str(DATA), "--split", "synthetic",
                 "--out", str(scenes)]) == 0
    assert main(["evaluate", "--scenes", str(scenes), "--human", "--csv", str(out)]) == 0
    ref = _navsim_human()
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 20
    for r in rows:
        assert r["valid"] == "1"
        for attr, col in COLUMNS.items():  # the stored precision of a scene dataset (module docstring)
            assert float(r[attr]) == pytest.approx(float(ref[r["token"]][col]), abs=5e-5), (r["token"], attr)
