"""Balanced building, the dataset on disk, the CLI, and the objective probe (own answers 100, shuffled far lower)."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest

from geovla_core.cli.main import main
from geovla_core.errors import DatasetError
from geovla_core.qa.build import build_dataset, select_generators
from geovla_core.qa.dataset import GeoQADataset
from geovla_core.qa.probe import probe, read_answers, score_answer
from geovla_core.qa.records import read_records
from geovla_core.qa.sampling import balanced_samples, quotas


def test_quotas():
    assert quotas(3000, ["a", "b", "c", "d", "e"]) == dict.fromkeys("abcde", 600)
    assert quotas(7, ["a", "b", "c"]) == {"a": 3, "b": 2, "c": 2}


@pytest.fixture()
def built(tmp_path, scenes):
    return build_dataset(list(scenes.values()), tmp_path / "qa", 50, kind="static", seed=3)


def test_build_is_balanced_and_only_uses_scenes_with_answers(built, tmp_path):
    assert built.counts == dict.fromkeys(["lane", "geometry", "intersection", "boundary", "topology"], 10)
    recs = read_records(tmp_path / "qa")  # validates every record and that every image exists
    assert len(recs) == 50 and len({r.id for r in recs}) == 50
    assert recs[0].id.startswith("mapqa_") and recs[0].image.startswith("map_qa_images/")
    inter_scenes = {r.extra["scene"] for r in recs if r.category == "intersection"}
    assert inter_scenes <= {"four_way", "t_junction"}  # only scenes where the category has an answer
    # the two junction scenes are reused for 10 samples: with different questions where possible
    per_scene = Counter((r.extra["scene"], r.question) for r in recs if r.category == "intersection")
    assert len(per_scene) >= 6
    ds = GeoQADataset(tmp_path / "qa")
    item = ds[0]
    assert item["image"].dtype == np.uint8 and item["image"].shape == (16, 24, 3)
    assert item["text"] == item["answer"]


def test_build_is_deterministic(tmp_path, scenes):
    a = build_dataset(list(scenes.values()), tmp_path / "a", 25, seed=11).records
    b = build_dataset(list(scenes.values()), tmp_path / "b", 25, seed=11).records
    c = build_dataset(list(scenes.values()), tmp_path / "c", 25, seed=12).records
    assert a == b and a != c


def test_dynamic_build(tmp_path, scenes):
    res = build_dataset(list(scenes.values()), tmp_path / "dyn", 20, kind="dynamic", seed=0)
    assert set(res.counts) == {"dyn_count", "dyn_lead", "dyn_closing", "dyn_nearest", "dyn_motion"}
    assert all(v == 4 for v in res.counts.values()) and res.records[0].id.startswith("dynqa_")


def test_category_without_any_answer_is_a_clear_error(scenes):
    groups = select_generators("static")
    with pytest.raises(DatasetError, match="category 'intersection': none of the 1 scenes"):
        balanced_samples([scenes["straight"]], groups, 10)


def test_probe_scores_own_answers_100_and_shuffled_far_lower(built, tmp_path):
    recs = built.records
    own = probe(recs, {r.id: r.answer for r in recs})
    assert own.overall == 100.0 and own.static == 100.0 and own.dynamic is None
    rng = np.random.default_rng(0)
    answers = [r.answer for r in recs]
    shuffled = [answers[i] for i in rng.permutation(len(answers))]
    low = probe(recs, {r.id: a for r, a in zip(recs, shuffled)})
    assert low.overall < 60.0
    # shuffled within each category (same answer style, other scenes) still loses
    within = {}
    for cat in own.per_category:
        ids = [r for r in recs if r.category == cat]
        perm = rng.permutation(len(ids))
        within.update({r.id: ids[int(j)].answer for r, j in zip(ids, np.roll(np.arange(len(ids)), 1)[perm])})
    assert probe(recs, within).overall < 90.0
    missing = probe(recs, {})
    assert missing.overall == 0.0 and missing.missing_answers == len(recs)


def test_probe_reads_paraphrases():
    truth = {"left_boundary_m": 2.93, "right_boundary_m": 2.51}
    assert score_answer("Left road edge: roughly 3 metres away; right edge is 2.4 m off.", truth)[0] == 1.0
    assert score_answer("2.5 m to the right boundary and 2.9 m to the left one", truth)[0] == 1.0
    assert score_answer("About 4.0 m from the left boundary and 2.5 m from the right.", truth)[0] == 0.5
    lane = {"lane_count": 3, "ego_lane_from_left": 2}
    assert score_answer("I count 3 lanes going our way, and we are in the 2nd lane from the left.", lane)[0] == 1.0
    assert score_answer("The road has four lanes; the ego vehicle is in the second lane from the left.", lane)[0] == 0.5
    speed = {"lead_speed_mps": 8.3, "lead_distance_m": 30.0}
    assert score_answer("A car is 31 m ahead, moving at 30 km/h.", speed)[0] == 1.0
    turns = {"maneuver_left": "not_allowed", "maneuver_straight": "allowed", "maneuver_right": "allowed"}
    assert score_answer("Going straight or turning right is possible, but a left turn is prohibited.", turns)[0] == 1.0
    assert score_answer("All turns are possible: left, straight and right.", turns)[0] < 1.0
    shape = {"road_shape": "right", "radius_m": 200.0}
    assert score_answer("It bends to the right with a radius near 180 m.", shape)[0] == 1.0
    assert score_answer("The road is straight.", shape)[0] == 0.0
    with pytest.raises(DatasetError, match="unknown to the probe"):
        score_answer("x", {"no_such_fact": 1})


def test_cli_stats_and_probe(built, tmp_path, capsys):
    root = tmp_path / "qa"
    assert main(["qa", "stats", str(root), "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert stats["records"] == 50 and stats["per_category"]["boundary"]["count"] == 10
    assert stats["per_category"]["all"]["distinct_questions"] > 10
    answers = tmp_path / "answers.jsonl"
    answers.write_text("".join(json.dumps({"id": r.id, "answer": r.answer}) + "\n" for r in built.records))
    assert main(["qa", "probe", str(root), "--answers", str(answers), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["overall"] == 100.0 and out["per_category"]["lane"] == 100.0
    assert read_answers(answers)[built.records[0].id] == built.records[0].answer
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"id": "mapqa_000000", "answer": "x"}\n{"id": 3}\n')
    assert main(["qa", "probe", str(root), "--answers", str(bad)]) == 1
    assert "bad.jsonl:2" in capsys.readouterr().err
