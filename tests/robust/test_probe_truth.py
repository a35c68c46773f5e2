"""Issue 18 item 9: a Geo-QA record whose truth has the wrong type (``lane_count: "many"``) is refused
when read, naming the line and the fact, instead of crashing the probe."""

from __future__ import annotations

import json

import pytest

from geovla_core.cli.main import main


def _record(truth, i=0):
    return {"id": f"mapqa_{i:06d}", "image": "map_qa_images/a.jpg", "category": "lane",
            "conversations": [{"from": "human", "value": "<image>\nHow many lanes?"},
                              {"from": "gpt", "value": "There are 3 lanes."}], "truth": truth}


@pytest.mark.parametrize("truth, message", [
    ({"lane_count": "many"}, "truth fact 'lane_count' must be a whole number >= 0, got 'many'"),
    ({"lane_count": 2.5}, "truth fact 'lane_count' must be a whole number >= 0, got 2.5"),
    ({"lane_count": True}, "truth fact 'lane_count' must be a whole number"),
    ({"radius_m": "40"}, "truth fact 'radius_m' must be a number, got '40'"),
    ({"ego_lane_from_left": 0}, "truth fact 'ego_lane_from_left' must be a whole number >= 1"),
    ({"road_shape": 3}, "truth fact 'road_shape' must be one of left, right, straight, got 3"),
])
def test_bad_truth_is_a_one_line_error(tmp_path, capsys, truth, message):
    data = tmp_path / "geo_qa.jsonl"
    data.write_text(json.dumps(_record({"lane_count": 3})) + "\n" + json.dumps(_record(truth, 1)) + "\n")
    answers = tmp_path / "answers.json"
    answers.write_text(json.dumps({"mapqa_000000": "3 lanes", "mapqa_000001": "3 lanes"}))
    assert main(["qa", "probe", str(data), "--answers", str(answers)]) == 1
    err = capsys.readouterr().err.strip()
    assert f"geo_qa.jsonl:2: {message}" in err and "Traceback" not in err and len(err.splitlines()) == 1


def test_good_truth_still_scores(tmp_path, capsys):
    data = tmp_path / "geo_qa.jsonl"
    data.write_text(json.dumps(_record({"lane_count": 3})) + "\n")
    answers = tmp_path / "answers.json"
    answers.write_text(json.dumps({"mapqa_000000": "There are 3 lanes."}))
    assert main(["qa", "probe", str(data), "--answers", str(answers), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["overall"] == 100.0
