"""Issue 18 items 3, 4, 6: a missing or invalid scene never improves the score silently; duplicate
tokens in a .json file are an error; poses must be numbers; ``--json`` is strict JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest

from geovla_core.cli.main import main
from geovla_core.scoring import load_predictions
from geovla_core.scoring.errors import PredictionError

from .conftest import write_fixture_scenes


@pytest.fixture()
def scenes(tmp_path):
    return write_fixture_scenes(tmp_path, 4)


def _write(tmp_path, recs, name="preds.json"):
    preds = {r["scene"]["id"]: {"poses": r["scene"]["agent_trajectory"], "interval_length": 0.5} for r in recs}
    path = tmp_path / name
    path.write_text(json.dumps(preds))
    return path


def test_missing_scene_fails_by_default_and_reports_both_means(scenes, tmp_path, capsys):
    path, recs = scenes
    preds = _write(tmp_path, recs[:3])
    assert main(["evaluate", "--scenes", str(path), "--predictions", str(preds)]) == 3
    cap = capsys.readouterr()
    assert "1 of 4 scenes are missing or invalid" in cap.err and "--allow-invalid" in cap.err
    valid = np.mean([r["navsim"]["score"] for r in recs[:3]])
    assert f"valid scenes (NAVSIM's report): {100 * valid:.1f}" in cap.out
    assert f"invalid ones scored 0: {100 * valid * 3 / 4:.1f}" in cap.out
    assert main(["evaluate", "--scenes", str(path), "--predictions", str(preds), "--allow-invalid", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["score"] == pytest.approx(valid, abs=1e-12)
    assert summary["score_all_scenes"] == pytest.approx(valid * 3 / 4, abs=1e-12)


def test_complete_predictions_exit_zero(scenes, tmp_path, capsys):
    path, recs = scenes
    assert main(["evaluate", "--scenes", str(path), "--predictions", str(_write(tmp_path, recs))]) == 0
    assert "scored 0" not in capsys.readouterr().out


def test_json_output_has_no_nan(scenes, tmp_path, capsys):
    path, recs = scenes
    preds = tmp_path / "none.json"
    preds.write_text(json.dumps({recs[0]["scene"]["id"]: {"poses": [[float("nan"), 0, 0]] * 8}}))
    assert main(["evaluate", "--scenes", str(path), "--predictions", str(preds), "--json", "--allow-invalid"]) == 0
    text = capsys.readouterr().out
    summary = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} is not JSON"))
    assert summary["n_valid"] == 0 and summary["score"] is None


def test_duplicate_token_in_json_is_an_error(tmp_path):
    path = tmp_path / "dup.json"
    path.write_text('{"a": {"poses": [[1, 0, 0]]},\n "b": {"poses": [[1, 0, 0]]},\n "a": {"poses": [[2, 0, 0]]}}')
    with pytest.raises(PredictionError, match=r"dup.json:3: duplicate prediction for scene token 'a'"):
        load_predictions(path)
    env = tmp_path / "env.json"
    env.write_text('{"format": "geovla-predictions/1", "predictions": '
                   '{"a": {"poses": [[1, 0, 0]]}, "a": {"poses": [[1, 0, 0]]}}}')
    with pytest.raises(PredictionError, match="duplicate prediction for scene token 'a'"):
        load_predictions(env)


@pytest.mark.parametrize("bad", ["1.0", True, None])
def test_pose_coordinates_must_be_numbers(scenes, tmp_path, capsys, bad):
    path, recs = scenes
    poses = [list(p) for p in recs[0]["scene"]["agent_trajectory"]]
    poses[2][0] = bad
    preds = {r["scene"]["id"]: {"poses": r["scene"]["agent_trajectory"]} for r in recs}
    preds[recs[0]["scene"]["id"]] = {"poses": poses}
    file = tmp_path / "p.json"
    file.write_text(json.dumps(preds))
    assert main(["evaluate", "--scenes", str(path), "--predictions", str(file), "--json", "--allow-invalid"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_invalid"] == 1
    token, reason = summary["invalid"][0]
    assert token == recs[0]["scene"]["id"] and "poses[2][0]" in reason and "expected a number" in reason
