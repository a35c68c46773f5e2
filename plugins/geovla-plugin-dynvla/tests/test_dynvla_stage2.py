"""Stage 2 with this plugin's planner: only the decoder trains, the loss falls, the backbone is untouched;
and the planner on a real (tiny, random) Hugging Face LLaVA backbone, saved and reloaded through the registry."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from geovla_plugin_dynvla import build_planner

from geovla_core import get_registry
from geovla_core.recipe.stage2 import finetune

SIZES = dict(d_model=64, num_layers=2, num_heads=4)


def test_stage2_trains_only_the_decoder(backbone, dataset, tmp_path):
    torch.manual_seed(0)
    planner = build_planner({"backbone": backbone, **SIZES})
    frozen = {k: v.clone() for k, v in backbone.state_dict().items()}
    res = finetune(planner, dataset, {"epochs": 25, "batch_size": 16, "progress": False, "device": "cpu",
                                      "optim": {"lr": 3e-3}, "cache": {"enabled": True}}, tmp_path)
    assert all(torch.equal(v, frozen[k]) for k, v in backbone.state_dict().items())
    losses = [r["loss"] for r in res.history]
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5]), losses
    assert res.cache_bytes > 0 and res.planner_dir is not None
    loaded = build_planner({"pretrained": str(res.planner_dir), "backbone": backbone})
    np.testing.assert_array_equal(loaded.plan(dataset[0][0]).poses, planner.plan(dataset[0][0]).poses)


def test_on_a_tiny_hugging_face_backbone(dataset, tmp_path):
    pytest.importorskip("geovla_adapter_hf")
    hf = get_registry("backbone").get("llava")({"tiny": {"seed": 0, "image_size": 32, "layers": 1}})
    torch.manual_seed(0)
    planner = build_planner({"backbone": hf, **SIZES})
    traj = planner.plan(dataset[0][0])
    assert traj.poses.shape == (8, 3) and np.isfinite(traj.poses).all()
    planner.save_pretrained(tmp_path / "p")
    again = get_registry("planner").get("dynvla")({"pretrained": str(tmp_path / "p")})  # backbone via its family
    np.testing.assert_allclose(again.plan(dataset[0][0]).poses, traj.poses, atol=1e-5)
