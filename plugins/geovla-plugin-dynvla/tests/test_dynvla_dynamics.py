"""DynVLA's dynamics tokens against the original's definition: camera frames and bird's-eye maps rendered from
the scenes (t - 1 s, t, t + 1 s, t + 2 s), the dynamics tokenizer (an encoder over adjacent frames, separate
ego / environment VQ codebooks, the ego-action regulariser, future image and BEV decoders conditioned on the
current state), the <BOD> dynamics <EOD> <BOA> actions <EOA> layout, and inference without future frames."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from geovla_plugin_dynvla import DynVLAConfig, DynVLAPlanner, build_planner
from geovla_plugin_dynvla import modeling_dynamics, processing_dynamics
from geovla_plugin_dynvla.modeling_dynamics import DynamicsTokenizer, DynamicsTokenizerConfig, fit_dynamics_tokenizer
from geovla_plugin_dynvla.modeling_dynvla import DynVLADecoder
from geovla_plugin_dynvla.processing_dynamics import (GRID_X, GRID_Y, bev_frame, dynamics_targets, ego_actions,
                                                      front_frame, past_front_frame)
from geovla_plugin_dynvla.processing_dynvla import cot_sequence

from geovla_core.recipe.stage2 import finetune
from geovla_core.scenes.camera import Camera, CameraConfig
from geovla_core.scenes.frames import world_to_ego_poses
from geovla_core.scenes.render import Boxes, render_front
from geovla_core.testing import decoder_inputs, scene_dataset

SIZES = dict(d_model=32, num_layers=2, num_heads=2, ffn_dim=64, dynamics_transitions=2, dynamics_fit_steps=40)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    return scene_dataset(tmp_path_factory.mktemp("dyn_scenes"), 8)


@pytest.fixture(scope="module")
def targets(scenes):
    return {k: torch.from_numpy(v) for k, v in
            dynamics_targets([scenes.scene(i, load_image=False) for i in range(len(scenes))]).items()}


def _moving(scenes):
    return next(s for s in (scenes.scene(i) for i in range(len(scenes))) if s.ego_state.velocity[0] > 2.0)


def test_front_frames_at_past_now_and_future(scenes):
    scene = _moving(scenes)
    now = front_frame(scene, 0.0)
    assert now.shape == (32, 64, 3) and now.dtype == np.uint8
    np.testing.assert_array_equal(now, scene.image)  # the dataset's own 32 x 64 render of t = 0
    for s, ego, k in ((-1.0, scene.history_world()[1], 2), (1.0, scene.expert_world()[1], 10)):
        tracks = scene.past_agents if s < 0 else scene.agents
        local = world_to_ego_poses(tracks.poses[k], ego)
        boxes = Boxes.from_agents(local[:, :2], local[:, 2], tracks.sizes[:, 0], tracks.sizes[:, 1], tracks.types)
        want = render_front(scene.load_map(), ego, boxes, Camera(CameraConfig(height=32, width=64)))
        np.testing.assert_array_equal(front_frame(scene, s), want)
        assert not np.array_equal(want, now)  # the ego moved
    np.testing.assert_array_equal(past_front_frame(scene), front_frame(scene, -1.0))


def test_bev_frames_are_in_the_ego_frame_of_their_time(scenes):
    scene = _moving(scenes)
    cell = lambda x, y: (int((x - GRID_X[0]) / (GRID_X[1] - GRID_X[0]) * 32), int((y - GRID_Y[0]) / (GRID_Y[1] - GRID_Y[0]) * 32))  # noqa: E731
    for s in (0.0, 1.0, 2.0):
        m = bev_frame(scene, s)
        assert m.shape == (2, 32, 32) and set(np.unique(m)) <= {0.0, 1.0}
        assert m[0][cell(1.0, 0.0)] == 1.0  # the ego drives on the drivable area
        poses, _, _ = scene.agents_at(s)
        local = world_to_ego_poses(poses, scene.ego_pose_at(s))
        for x, y, _ in local:
            if GRID_X[0] + 1 < x < GRID_X[1] - 1 and GRID_Y[0] + 1 < y < GRID_Y[1] - 1:
                assert m[1][cell(x, y)] == 1.0
    acts = ego_actions(scene)
    np.testing.assert_allclose(acts[0], scene.expert.poses[1], atol=1e-9)
    assert acts.shape == (2, 3)


def test_targets_shapes(targets, scenes):
    n = len(scenes)
    assert targets["images"].shape == (n, 3, 3, 32, 64) and targets["images"].dtype == torch.float32
    assert 0.0 <= float(targets["images"].min()) and float(targets["images"].max()) <= 1.0
    assert targets["bev"].shape == (n, 3, 2, 32, 32) and targets["actions"].shape == (n, 2, 3)


def test_tokenizer_shapes_two_codebooks_and_the_ego_regulariser(targets):
    torch.manual_seed(0)
    tok = DynamicsTokenizer(DynamicsTokenizerConfig())
    c = tok.config
    assert (c.codes, c.code_dim, c.queries) == (64, 32, 4)  # DynVLA's 64 codes of dim 32, 4 + 4 tokens
    assert tok.ego_vq.codebook.weight.shape == tok.env_vq.codebook.weight.shape == (64, 32)
    assert tok.ego_vq.codebook.weight.data_ptr() != tok.env_vq.codebook.weight.data_ptr()
    img, bev, act = targets["images"][:4], targets["bev"][:4], targets["actions"][:4]
    codes, ids, _ = tok.quantise(img[:, 0], img[:, 1])
    assert codes.shape == (4, 8, 32) and ids.shape == (4, 8)
    np.testing.assert_allclose(codes[:, :4].detach(), tok.ego_vq.codebook(ids[:, :4]).detach(), atol=1e-6)
    np.testing.assert_allclose(codes[:, 4:].detach(), tok.env_vq.codebook(ids[:, 4:]).detach(), atol=1e-6)
    # the decoders reconstruct the FUTURE frames from the current ones
    assert tok.reconstruct_image(img[:, 0], codes).shape == (4, 3, 32, 64)
    assert tok.reconstruct_bev(bev[:, 0], codes).shape == (4, 2, 32, 32)
    # the ego-action regulariser reads the ego codes only, against the ground-truth action
    other = codes.clone()
    other[:, 4:] += 1.0
    assert torch.equal(tok.ego_action(codes), tok.ego_action(other))
    with torch.no_grad():
        out = tok.loss(img, bev, act)
        codes_all, _, _ = tok.quantise(img[:, :-1].flatten(0, 1), img[:, 1:].flatten(0, 1))
        want = torch.nn.functional.mse_loss(tok.action_head(codes_all[:, :4].flatten(1)),
                                            (act / torch.tensor(c.action_scale)).flatten(0, 1))
    assert float(out["ego_action"]) == pytest.approx(float(want), rel=1e-5)
    assert float(out["loss"]) == pytest.approx(float(out["image"] + out["bev"] + out["vq"] + out["ego_action"]), rel=1e-5)
    with pytest.raises(Exception, match="images must be"):
        tok.encode(img[:, :, :, :16])


def test_tokenizer_learns(targets):
    torch.manual_seed(0)
    tok = DynamicsTokenizer(DynamicsTokenizerConfig())
    args = (targets["images"], targets["bev"], targets["actions"])
    with torch.no_grad():
        before = {k: float(v) for k, v in tok.loss(*args).items()}
    fit_dynamics_tokenizer(tok, *args, steps=80, batch_size=8)
    with torch.no_grad():
        after = {k: float(v) for k, v in tok.loss(*args).items()}
    for k, factor in (("image", 0.5), ("bev", 0.5), ("ego_action", 0.8)):
        assert after[k] < factor * before[k], (k, before, after)
    ids = tok.encode(targets["images"])
    assert ids.shape == (len(targets["images"]), 16) and ids.min() >= 0 and ids.max() < 64


def test_sequence_layout():
    actions = torch.tensor([[7, 8, 2, 0], [9, 2, 0, 0]])  # ids ending in <EOA> = 2, padded with 0
    dyn = torch.tensor([[11, 12], [13, 14]])
    seq = cot_sequence(actions, dyn, bod=3, eod=4, boa=1)
    assert seq.tolist() == [[3, 11, 12, 4, 1, 7, 8, 2, 0], [3, 13, 14, 4, 1, 9, 2, 0, 0]]
    assert cot_sequence(actions, bod=3, eod=4, boa=1).tolist() == [[1, 7, 8, 2, 0], [1, 9, 2, 0, 0]]


def test_original_preset_turns_the_dynamics_tokens_on():
    cfg = DynVLAConfig.original()
    assert cfg.dynamics_transitions == 2 and cfg.dynamics_codes == 64 and cfg.dynamics_queries == 4
    small = DynVLAConfig.original(d_model=32, num_layers=1, num_heads=2, ffn_dim=64)
    dec = DynVLADecoder(small, feature_dim=16)
    assert dec.n_dyn == 16 and dec.total_vocab == dec.dyn_base + 128
    assert isinstance(dec.dynamics_tokenizer, DynamicsTokenizer)


def test_stage2_with_dynamics_tokens_then_planning_without_future_frames(scenes, backbone, tmp_path, monkeypatch):
    torch.manual_seed(0)
    planner = build_planner({"backbone": backbone, **SIZES})
    dec = planner.decoder
    assert dec.n_dyn == 16 and dec.pos_emb.num_embeddings == dec.prefix_len + 18 + 1 + 24 + 1
    res = finetune(planner, scenes, {"max_steps": 25, "batch_size": 8, "progress": False, "device": "cpu",
                                     "optim": {"lr": 3e-3}}, tmp_path)
    losses = [r["loss"] for r in res.history]
    assert dec.config.dynamics_fitted and np.mean(losses[-5:]) < 0.7 * np.mean(losses[:5]), losses
    x = decoder_inputs(planner, [scenes[i].input for i in range(4)])
    tokens = dec.decode_tokens(*x)
    dyn = dec.last_dynamics - dec.dyn_base
    assert dyn.shape == (4, 16)
    ego_pos = (torch.arange(16) % 8) < 4
    assert (dyn[:, ego_pos] < 64).all() and (dyn[:, ~ego_pos] >= 64).all()  # each code from its own codebook
    assert torch.equal(tokens, dec.decode_tokens(*x, use_cache=False))  # the KV cache with dynamics tokens too
    assert dec.predict(*x).shape == (4, 8, 3)
    expected = planner.plan(scenes[0].input).poses

    # save / load: decoder, FAST tokenizer and the dynamics tokenizer's weights (safetensors, the core's base)
    loaded = DynVLAPlanner.from_pretrained(res.planner_dir, backbone=backbone)
    assert loaded.decoder.config.dynamics_fitted
    for k, v in dec.dynamics_tokenizer.state_dict().items():
        assert torch.equal(v, loaded.decoder.dynamics_tokenizer.state_dict()[k]), k

    # inference never renders or encodes a frame: planning works with every future-frame path broken
    def broken(*a, **k):
        raise AssertionError("a future frame was read at inference")

    for mod, names in ((processing_dynamics, ("front_frame", "bev_frame", "dynamics_targets")),
                       (modeling_dynamics.DynamicsTokenizer, ("quantise", "encode", "forward"))):
        for name in names:
            monkeypatch.setattr(mod, name, broken)
    np.testing.assert_array_equal(loaded.plan(scenes[0].input).poses, expected)
    with pytest.raises(Exception, match="dynamics targets"):
        dec.loss(*x, torch.zeros(4, 8, 3))
    poses, sampled = dec.rl_sample(*x, group=2)
    logp = dec.rl_log_prob(*x, sampled)
    assert sampled.shape[1] == 16 + logp.shape[1] and torch.isfinite(logp).all()


def test_dynamics_need_scenes(backbone, dataset, tmp_path):
    planner = build_planner({"backbone": backbone, **SIZES})
    with pytest.raises(Exception, match="scene samples"):
        finetune(planner, dataset, {"max_steps": 1, "progress": False, "device": "cpu"}, tmp_path)


def test_scenes_without_past_agents_still_train(scenes, backbone, tmp_path):
    """Datasets written before past agents were stored: the dynamics targets (0, 1, 2 s) need none of them."""
    from dataclasses import replace

    old = [replace(scenes.scene(i, load_image=False), past_agents=None) for i in range(3)]
    out = dynamics_targets(old)
    assert out["images"].shape[:2] == (3, 3)
    with pytest.raises(Exception, match="no past agent states"):
        past_front_frame(old[0])
