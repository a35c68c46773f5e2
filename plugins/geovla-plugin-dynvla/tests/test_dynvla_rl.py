"""GRPO (DynVLA's RFT) with geovla's PDM scorer as the reward: on a few scenes of a bundled map, RL raises the mean
PDMS of the plans the (under-trained) stage-2 planner samples there."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from geovla_plugin_dynvla import build_planner

from geovla_core import images_to_tensor, stack_inputs
from geovla_core.recipe.rl import reinforce
from geovla_core.recipe.stage2 import finetune
from geovla_core.testing import TinyBackbone

pytestmark = pytest.mark.slow  # ~30 s: six scenes, 10 stage-2 and 20 RL steps


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    from geovla_core.scenes.build import BuildConfig, build_dataset, bundled_map_files
    from geovla_core.scenes.dataset import SceneDataset
    from geovla_core.scoring.from_scene import scoring_scene
    from geovla_core.scoring.reward import PDMSReward

    out = tmp_path_factory.mktemp("rl_scenes")
    build_dataset(BuildConfig(maps=[bundled_map_files()[0]], n=6, include_logged=False, seed=0), out)
    ds = SceneDataset(out)
    scoring = [scoring_scene(ds.scene(i, load_image=False)) for i in range(len(ds))]
    return ds, [s.token for s in scoring], PDMSReward(scoring)


def _sampled_pdms(planner, ds, tokens, reward, group=16, seed=123):
    inputs = [ds[i].input for i in range(len(ds))]
    b = stack_inputs(inputs)
    with torch.no_grad():
        feats = planner.backbone.encode(images_to_tensor(b["images"]), planner.prompts(inputs))
    torch.manual_seed(seed)
    poses, _ = planner.decoder.rl_sample(feats, torch.from_numpy(b["history"]), torch.from_numpy(b["ego_state"]),
                                         torch.from_numpy(b["command"]), group=group)
    return float(reward([t for t in tokens for _ in range(group)], poses.numpy()).mean())


def test_grpo_raises_the_mean_pdms_of_sampled_plans(scenes, tmp_path):
    ds, tokens, reward = scenes
    torch.set_num_threads(1)
    torch.manual_seed(0)
    planner = build_planner({"backbone": TinyBackbone().eval(), "d_model": 32, "num_layers": 2, "num_heads": 2, "ffn_dim": 64})
    finetune(planner, ds, {"max_steps": 10, "batch_size": 6, "progress": False, "device": "cpu",
                           "optim": {"lr": 3e-3}, "save_planner": False}, tmp_path / "s2")
    before = _sampled_pdms(planner, ds, tokens, reward)
    # GRPO: 8 samples, clip 0.2, KL 1e-3 to the stage-2 policy
    res = reinforce(planner, ds, lambda idx, poses: reward([tokens[i] for i in idx], poses),
                    {"preset": "grpo", "steps": 20, "scenes_per_step": 6, "device": "cpu",
                     "progress": False, "optim": {"lr": 1e-2}, "save_planner": False}, tmp_path / "rl")
    after = _sampled_pdms(planner, ds, tokens, reward)
    assert after > before + 0.1, (before, after)
    assert res.reward_samples_per_s > 0 and np.isfinite([r["loss"] for r in res.history]).all()
