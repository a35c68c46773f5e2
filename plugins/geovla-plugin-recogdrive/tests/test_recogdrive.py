from __future__ import annotations

import numpy as np
import pytest
import torch
from geovla_plugin_recogdrive import (
    DDIMScheduler,
    ReCogDriveConfig,
    ReCogDrivePlanner,
    TrajectoryNormalizer,
    build_planner,
    cosine_betas,
    ego_status,
)
from geovla_plugin_recogdrive import plugin as recogdrive_plugin

from geovla_core import BackboneOutput, ConfigError, check_planner, get_registry
from geovla_core.plugins import GeovlaPluginManager
from geovla_core.testing import decoder_inputs

TINY = dict(d_model=64, num_layers=4, num_heads=4)


def batch(planner, samples):
    target = torch.from_numpy(np.stack([s[1].poses for s in samples])).float()
    return (*decoder_inputs(planner, samples), target)


def test_cosine_schedule_and_ddim_timesteps():
    betas = cosine_betas(100)
    assert betas.shape == (100,) and (betas > 0).all() and (betas <= 0.999).all()
    sched = DDIMScheduler(100, 5)
    assert sched.timesteps.tolist() == [80, 60, 40, 20, 0]
    assert (sched.alphas_cumprod.diff() < 0).all()


def test_ddim_with_the_true_noise_recovers_the_clean_sample():
    sched = DDIMScheduler(100, 5)
    torch.manual_seed(0)
    x0 = torch.rand(3, 8, 3) * 1.6 - 0.8
    eps = torch.randn_like(x0)
    x = sched.add_noise(x0, eps, torch.full((3,), 80))
    for t in sched.timesteps.tolist():
        x = sched.step(eps, t, x)
    torch.testing.assert_close(x, x0, atol=1e-5, rtol=0)


def test_normalizer_uses_the_original_ranges_and_clamps_only_outputs():
    norm = TrajectoryNormalizer(ReCogDriveConfig())
    poses = torch.tensor([[[-1.57, -19.68, -1.67], [65.17, 22.32, 1.86], [200.0, -50.0, 0.0]]])
    n = norm.normalize(poses)
    torch.testing.assert_close(n[0, :2], torch.tensor([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]))
    assert n[0, 2, 0] > 1.0 and n[0, 2, 1] < -1.0  # training targets are not clamped (norm_odo)
    out = norm.denormalize(n)  # sampled outputs are clipped to the ranges
    assert out[0, 2, 0] == pytest.approx(65.17) and out[0, 2, 1] == pytest.approx(-19.68)
    inside = torch.tensor([[[10.0, 2.0, 0.3]]])
    torch.testing.assert_close(norm.denormalize(norm.normalize(inside)), inside)


def test_ego_status_is_command_one_hot_velocity_acceleration():
    s = ego_status(torch.tensor([[5.0, 0.0, 1.0, -1.0]]), torch.tensor([2]), state_scale=10.0)
    torch.testing.assert_close(s, torch.tensor([[0.0, 0.0, 1.0, 0.0, 0.5, 0.0, 0.1, -0.1]]))


def test_config_errors(backbone):
    with pytest.raises(ConfigError, match="num_layer"):
        build_planner({"backbone": backbone, "num_layer": 2})
    with pytest.raises(ConfigError, match="inference_steps"):
        build_planner({"backbone": backbone, "inference_steps": 200})
    assert ReCogDriveConfig.original().d_model == 384 and ReCogDriveConfig.original().num_layers == 16
    with pytest.raises(ConfigError, match="sampler"):
        build_planner({"backbone": backbone, "sampler": "ddpm"})
    with pytest.raises(ConfigError, match="size"):
        ReCogDriveConfig.original(size="huge")


def test_blocks_alternate_and_start_as_identity(backbone, dataset):
    planner = build_planner({"backbone": backbone, **TINY})
    dec = planner.decoder
    assert [b.cross for b in dec.blocks] == [False, True, False, True]
    feats = batch(planner, dataset[:2])[0]
    tokens, c = torch.randn(2, 8, 64), torch.randn(2, 64)
    ctx = dec.feature_encoder(feats.hidden_states)
    for block in dec.blocks:  # adaLN-Zero gates are zero at init
        torch.testing.assert_close(block(tokens, c, block.context_kv(ctx), feats.attention_mask.bool()), tokens)


def test_cross_attention_ignores_masked_tokens(backbone, dataset):
    torch.manual_seed(0)
    planner = build_planner({"backbone": backbone, **TINY})
    for p in planner.decoder.parameters():  # make every block active
        torch.nn.init.normal_(p, 0, 0.2)
    feats, hist, ego, cmd, _ = batch(planner, dataset[:2])
    padded = BackboneOutput(torch.cat([feats.hidden_states, torch.randn(2, 5, 32) * 100], 1),
                            torch.cat([feats.attention_mask, torch.zeros(2, 5, dtype=torch.long)], 1))
    torch.testing.assert_close(planner.decoder.predict(padded, hist, ego, cmd), planner.decoder.predict(feats, hist, ego, cmd))


def test_loss_falls_and_sampling_approaches_the_expert(backbone, dataset):
    torch.manual_seed(0)
    planner = build_planner({"backbone": backbone, **TINY})
    check_planner(planner)
    feats, hist, ego, cmd, target = batch(planner, dataset)
    dec = planner.decoder

    def eval_loss():
        torch.manual_seed(99)  # same timesteps and noise each evaluation
        with torch.no_grad():
            return sum(dec.loss(feats, hist, ego, cmd, target).item() for _ in range(8)) / 8

    first = eval_loss()
    err0 = (dec.predict(feats, hist, ego, cmd) - target)[..., :2].norm(dim=-1).mean().item()
    opt = torch.optim.AdamW(dec.parameters(), lr=2e-3)
    torch.manual_seed(1)
    for _ in range(60):
        loss = dec.loss(feats, hist, ego, cmd, target)
        opt.zero_grad()
        loss.backward()
        opt.step()
    last = eval_loss()
    err = (dec.predict(feats, hist, ego, cmd) - target)[..., :2].norm(dim=-1).mean().item()
    assert last < 0.5 * first, (first, last)
    assert err < 0.5 * err0, (err0, err)


def test_inference_is_deterministic_and_a_diverged_chain_is_an_invalid_plan(backbone, dataset):
    planner = build_planner({"backbone": backbone, **TINY})
    a, b = planner.plan(dataset[0][0]), planner.plan(dataset[0][0])
    np.testing.assert_array_equal(a.poses, b.poses)
    assert a.poses.shape == (8, 3) and np.isfinite(a.poses).all()
    inputs = batch(planner, dataset[:3])[:4]
    feats = inputs[0]
    feats.hidden_states[1] = float("inf")  # one sample's features diverged: only its plan is invalid
    out = planner.decoder.predict(*inputs)
    assert out.shape == (3, 8, 3) and torch.isnan(out[1]).all() and torch.isfinite(out[[0, 2]]).all()


def test_save_load_round_trip_gives_identical_outputs(backbone, dataset, backbone_family, tmp_path):
    torch.manual_seed(0)
    planner = build_planner({"backbone": backbone, **TINY})
    for p in planner.decoder.parameters():
        torch.nn.init.normal_(p, 0, 0.1)
    planner.save_pretrained(tmp_path / "p")
    loaded = get_registry("planner").get("recogdrive")({"pretrained": str(tmp_path / "p")})
    assert isinstance(loaded, ReCogDrivePlanner)
    for inp, _ in dataset[:4]:
        np.testing.assert_array_equal(planner.plan(inp).poses, loaded.plan(inp).poses)


def test_plugin_registers_the_planner_through_the_hook():
    pm = GeovlaPluginManager()
    pm.register(recogdrive_plugin, "recogdrive")
    assert pm.failures == [] and pm.registry("planner").get("recogdrive").resolve() == build_planner


def test_initial_noise_scale_zero_starts_at_the_prior_mean(backbone, dataset):
    """initial_noise_scale=0: the plan no longer depends on sample_seed; the default (1) does."""
    inputs = batch(build_planner({"backbone": backbone, **TINY}), dataset[:4])[:4]

    def plan(scale, seed):
        torch.manual_seed(0)  # the same decoder weights for every call
        planner = build_planner({"backbone": backbone, **TINY, "initial_noise_scale": scale, "sample_seed": seed})
        return planner.decoder.predict(*inputs)

    torch.testing.assert_close(plan(0.0, 0), plan(0.0, 7), rtol=0, atol=0)
    assert not torch.equal(plan(1.0, 0), plan(1.0, 7))
    assert not torch.equal(plan(0.0, 0), plan(1.0, 0))
    with pytest.raises(ConfigError, match="initial_noise_scale"):
        build_planner({"backbone": backbone, **TINY, "initial_noise_scale": -0.5})


def test_a_diverged_sample_is_an_invalid_plan_for_that_sample_only(backbone, dataset):
    """plan_batch: the diverged sample gets an InvalidPlan (the scorer counts it invalid), the rest of the
    batch is planned as without it; never an exception for the whole batch, never a pose-0 plan."""
    from geovla_core import InvalidPlan, Trajectory

    planner = build_planner({"backbone": backbone, **TINY}).eval()
    inputs = [s[0] for s in dataset[:3]]
    clean = planner.plan_batch(inputs)
    encode = planner.backbone.encode

    def diverging(images, prompts):
        out = encode(images, prompts)
        out.hidden_states[1] = float("inf")
        return out

    planner.backbone.encode = diverging
    plans = planner.plan_batch(inputs)
    assert isinstance(plans[1], InvalidPlan) and "non-finite" in plans[1].reason
    for i in (0, 2):
        assert isinstance(plans[i], Trajectory)
        np.testing.assert_array_equal(plans[i].poses, clean[i].poses)
