"""A planner's InvalidPlan (a diverged sample) is scored as an invalid scene with its reason, in memory and
through a predictions file, exactly like a missing prediction: never as a made-up trajectory."""

from __future__ import annotations

import json

import numpy as np
import pytest

from geovla_core import InvalidPlan, Trajectory, plans_from_poses
from geovla_core.cli.main import main
from geovla_core.scoring import as_trajectory, dump_predictions, load_predictions
from geovla_core.scoring.errors import PredictionError

from .conftest import write_fixture_scenes


@pytest.fixture()
def scenes(tmp_path):
    return write_fixture_scenes(tmp_path, 3)


def test_plans_from_poses_marks_only_the_non_finite_sample():
    poses = np.zeros((3, 8, 3))
    poses[:, :, 0] = np.arange(1, 9)
    poses[1, 4, 2] = np.nan
    plans = plans_from_poses(poses, 0.5)
    assert isinstance(plans[0], Trajectory) and isinstance(plans[2], Trajectory)
    assert isinstance(plans[1], InvalidPlan) and plans[1].num_poses == 8 and "non-finite" in plans[1].reason
    with pytest.raises(PredictionError, match="invalid plan"):
        as_trajectory(plans[1], where="prediction for x")


@pytest.mark.parametrize("suffix", [".json", ".jsonl"])
def test_an_invalid_plan_counts_as_an_invalid_scene(scenes, tmp_path, capsys, suffix):
    path, recs = scenes
    preds = {r["scene"]["id"]: Trajectory(np.asarray(r["scene"]["agent_trajectory"]), 0.5) for r in recs}
    bad = recs[1]["scene"]["id"]
    preds[bad] = InvalidPlan("the decoder's output is non-finite (diverged)")
    file = tmp_path / f"preds{suffix}"
    dump_predictions(preds, file)
    assert load_predictions(file)[bad]["poses"] is None
    assert main(["evaluate", "--scenes", str(path), "--predictions", str(file), "--allow-invalid", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_invalid"] == 1 and summary["invalid"][0][0] == bad
    assert "invalid plan" in summary["invalid"][0][1] and "diverged" in summary["invalid"][0][1]
    valid = [r["navsim"]["score"] for r in recs if r["scene"]["id"] != bad]
    assert summary["score_all_scenes"] == pytest.approx(sum(valid) / 3, abs=1e-12)
