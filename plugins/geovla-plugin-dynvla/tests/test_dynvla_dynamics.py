"""DynVLA's dynamics tokens: occupancy frames from the scenes' futures, the tokenizer (separate ego/env VQ
codebooks, reconstruction, ego-action regulariser) and <BOD> dynamics <EOD> <BOA> actions <EOA> decoding."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from geovla_plugin_dynvla import DynVLAPlanner, build_planner
from geovla_plugin_dynvla.modeling_dynamics import DynamicsTokenizer, DynamicsTokenizerConfig, fit_dynamics_tokenizer
from geovla_plugin_dynvla.processing_dynamics import GRID_X, GRID_Y, dynamics_frames, ego_actions

from geovla_core import images_to_tensor, stack_inputs
from geovla_core.recipe.stage2 import finetune

SIZES = dict(d_model=32, num_layers=2, num_heads=2, ffn_dim=64, dynamics_transitions=2, dynamics_fit_steps=60)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    from geovla_core.scenes.build import BuildConfig, build_dataset, bundled_map_files
    from geovla_core.scenes.camera import CameraConfig
    from geovla_core.scenes.dataset import SceneDataset

    out = tmp_path_factory.mktemp("dyn_scenes")
    maps = [p for p in bundled_map_files() if "simple_4way" in p.name]
    build_dataset(BuildConfig(maps=maps, n=8, seed=0, include_logged=False, camera=CameraConfig(height=32, width=64)),
                  out, overwrite=True)
    return SceneDataset(out)


def _inputs(planner, ds, n):
    inputs = [ds[i].input for i in range(n)]
    b = stack_inputs(inputs)
    with torch.no_grad():
        feats = planner.backbone.encode(images_to_tensor(b["images"]), planner.prompts(inputs))
    return feats, torch.from_numpy(b["history"]), torch.from_numpy(b["ego_state"]), torch.from_numpy(b["command"])


def test_frames_put_the_ego_and_the_agents_where_they_are(scenes):
    scene = scenes.scene(0, load_image=False)
    frames = dynamics_frames(scene)
    assert frames.shape == (3, 2, 32, 32) and set(np.unique(frames)) <= {0.0, 1.0}
    cell = lambda x, y: (int((x - GRID_X[0]) / (GRID_X[1] - GRID_X[0]) * 32), int((y - GRID_Y[0]) / (GRID_Y[1] - GRID_Y[0]) * 32))  # noqa: E731
    assert frames[0, 1][cell(1.4, 0.0)] == 1.0  # the ego box around its centre at t = 0
    x, y = scene.expert.poses[1, :2]  # 1 s ahead
    assert frames[1, 1][cell(x + 1.4, y)] == 1.0
    acts = ego_actions(scene)
    np.testing.assert_allclose(acts[0], scene.expert.poses[1], atol=1e-9)
    assert acts.shape == (2, 3)


def test_tokenizer_has_separate_codebooks_and_learns_to_reconstruct(scenes):
    torch.manual_seed(0)
    frames = torch.from_numpy(np.stack([dynamics_frames(scenes.scene(i, load_image=False)) for i in range(len(scenes))]))
    actions = torch.from_numpy(np.stack([ego_actions(scenes.scene(i, load_image=False)) for i in range(len(scenes))])).float()
    tok = DynamicsTokenizer(DynamicsTokenizerConfig())
    assert tok.ego_vq.codebook.weight is not tok.env_vq.codebook.weight
    with torch.no_grad():
        before = {k: float(v) for k, v in tok.loss(frames, actions).items()}
    fit_dynamics_tokenizer(tok, frames, actions, steps=80, batch_size=8)
    with torch.no_grad():
        after = {k: float(v) for k, v in tok.loss(frames, actions).items()}
    assert after["reconstruction"] < 0.5 * before["reconstruction"], (before, after)
    assert after["ego_action"] < before["ego_action"], (before, after)
    ids = tok.encode(frames)
    assert ids.shape == (len(scenes), 16) and ids.min() >= 0 and ids.max() < 64


def test_stage2_with_dynamics_tokens_then_decoding(scenes, backbone, tmp_path):
    torch.manual_seed(0)
    planner = build_planner({"backbone": backbone, **SIZES})
    dec = planner.decoder
    assert dec.n_dyn == 16 and dec.pos_emb.num_embeddings == dec.prefix_len + 18 + 1 + 24 + 1
    res = finetune(planner, scenes, {"max_steps": 25, "batch_size": 8, "progress": False, "device": "cpu",
                                     "optim": {"lr": 3e-3}}, tmp_path)
    losses = [r["loss"] for r in res.history]
    assert dec.config.dynamics_fitted and np.mean(losses[-5:]) < 0.7 * np.mean(losses[:5]), losses
    x = _inputs(planner, scenes, 4)
    tokens = dec.decode_tokens(*x)
    dyn = dec.last_dynamics - dec.dyn_base
    assert dyn.shape == (4, 16)
    ego_pos = (torch.arange(16) % 8) < 4
    assert (dyn[:, ego_pos] < 64).all() and (dyn[:, ~ego_pos] >= 64).all()  # each code from its own codebook
    assert torch.equal(tokens, dec.decode_tokens(*x, use_cache=False))  # the KV cache with dynamics tokens too
    assert dec.predict(*x).shape == (4, 8, 3)
    loaded = DynVLAPlanner.from_pretrained(res.planner_dir, backbone=backbone)
    np.testing.assert_array_equal(loaded.plan(scenes[0].input).poses, planner.plan(scenes[0].input).poses)
    with pytest.raises(Exception, match="dynamics targets"):
        dec.loss(*x, torch.zeros(4, 8, 3))
    poses, sampled = dec.rl_sample(*x, group=2)
    logp = dec.rl_log_prob(*x, sampled)
    assert sampled.shape[1] == 16 + logp.shape[1] and torch.isfinite(logp).all()


def test_dynamics_need_scenes(backbone, dataset, tmp_path):
    planner = build_planner({"backbone": backbone, **SIZES})
    with pytest.raises(Exception, match="scene samples"):
        finetune(planner, dataset, {"max_steps": 1, "progress": False, "device": "cpu"}, tmp_path)
