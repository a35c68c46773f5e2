"""Issue 18 item 19: stage 1 must improve held-out image-to-text retrieval on a case where it can: synthetic
road views whose answers state what is drawn (lane count, ego lane, curve), 48 samples held out and never
trained on, the full loss L_con + lambda * L_qa, 150 steps (~5 s)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "recipe"))

from _stage1_toy import ToyBackbone, toy_config  # noqa: E402

from geovla_core.recipe.stage1 import pretrain  # noqa: E402
from geovla_core.recipe.synthetic import make_synthetic_geoqa  # noqa: E402


@pytest.mark.parametrize("seed", [0, 1])
def test_stage1_improves_held_out_retrieval(tmp_path, seed):
    data = make_synthetic_geoqa(192, seed=seed, height=32, width=32)
    cfg = toy_config(**{"seed": seed, "max_steps": 150, "optim.lr": 1e-2, "data.eval_size": 48,
                        "data.batch_size": 16, "save_merged": False, "save_adapter": False})
    result = pretrain(ToyBackbone(seed=seed), data, cfg, tmp_path)
    before, after = result.eval_before, result.eval_after
    chance = after["chance"]  # exact chance level of i2t Recall@1 with the duplicate answers of the held-out set
    # measured (seeds 0 / 1): i2t .000 -> .271 / .083 -> .479 with chance .069 / .084
    assert before["i2t_acc"] < 2 * chance
    assert after["i2t_acc"] >= 3 * chance and after["i2t_acc"] >= before["i2t_acc"] + 0.15
    assert after["i2t_group_acc"] > 2 * after["chance_group"]  # within category, where the lane count must be read
    assert after["qa_loss"] < before["qa_loss"]
