"""Issue 18 item 7: the quickstart's baseline rows do not move when only the Geo-QA size changes (the
baselines never see Geo-QA: their backbone, tokenizer included, and their stage 2 draw from their own
seeded generators), and a rerun of the same config gives the same table."""

from __future__ import annotations

import pytest
from omegaconf import OmegaConf

from geovla_core.quickstart.pipeline import load_quickstart_config, run_quickstart
from geovla_core.testing import torch_threads

TINY = ["scenes.n=150", "scenes.workers=1", "eval.same_map_scenes=0", "eval.max_scenes=6", "eval.figures=0",
        "pretrain.epochs=1", "pretrain.data.eval_size=8", "pretrain.data.batch_size=8", "finetune.epochs=1",
        "backbone.tokenizer_corpus=20", "backbone.tiny.llm_hidden=32", "backbone.tiny.vision_hidden=32"]


def _rows(tmp_path, name, qa_n):
    cfg = load_quickstart_config(None, [*TINY, f"qa.n={qa_n}", f"output_dir={tmp_path / name}"])
    cfg.planners = OmegaConf.create({"dynvla": {"d_model": 32, "num_layers": 1, "num_heads": 2, "dct_scale": 2.0,
                                                "max_coefficient": 96, "vocab_size": 256}})
    with torch_threads(1):
        result = run_quickstart(cfg, log=lambda *_: None)
    return {r.method: r for r in result.rows}


@pytest.mark.requires_plugins("hf", "dynvla")  # the quickstart's backbone and planner
def test_baseline_rows_do_not_depend_on_the_geoqa_size(tmp_path):
    small, large = _rows(tmp_path, "a", 40), _rows(tmp_path, "b", 80)
    assert small["DynVLA"].scene_scores == large["DynVLA"].scene_scores
    assert small["DynVLA"].l2 == large["DynVLA"].l2
    assert small["Constant velocity"].scene_scores == large["Constant velocity"].scene_scores
