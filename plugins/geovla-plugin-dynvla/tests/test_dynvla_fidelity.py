"""FAST as specified (quantile normalisation fitted on training data, wrapped heading deltas, optional BPE,
<EOA>), the original preset's flags and SwiGLU, the KV cache and the RL log-probabilities."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from geovla_plugin_dynvla import DynVLAConfig, FASTActionTokenizer, build_planner, synthetic_trajectories
from geovla_plugin_dynvla.processing_dynvla import fit_quantiles, pose_deltas

from geovla_core.recipe.stage2 import finetune
from geovla_core.testing import decoder_inputs

TINY = dict(d_model=64, num_layers=2, num_heads=4, ffn_dim=128, vocab_size=700, max_coefficient=300)


def test_quantile_normalisation_round_trip_on_the_training_data():
    config = DynVLAConfig(**TINY)
    train = synthetic_trajectories(config, 2000, seed=7) * np.array([2.0, 1.0, 1.0])  # up to ~32 m/s
    tok = FASTActionTokenizer.fit(config, train)
    deltas = pose_deltas(train).reshape(-1, 3)
    z = tok.normalize(deltas)
    np.testing.assert_allclose(np.quantile(z, [0.01, 0.99], axis=0), [[-1, -1, -1], [1, 1, 1]], atol=1e-9)
    np.testing.assert_allclose(tok.denormalize(z), deltas, atol=1e-12)  # exact inverse
    assert tok.quantiles == fit_quantiles(train)
    held_out = synthetic_trajectories(config, 300, seed=8) * np.array([2.0, 1.0, 1.0])
    errs = []
    for scale in (10.0, 40.0):
        t = FASTActionTokenizer.fit(DynVLAConfig(**{**TINY, "dct_scale": scale}), train)
        rec = t.decode(t.encode(held_out))
        errs.append(np.linalg.norm(rec[..., :2] - held_out[..., :2], axis=-1).mean())
    assert errs[1] < 0.5 * errs[0] and errs[0] < 0.8, errs  # quantisation error only: no clipping at 32 m/s


def test_heading_deltas_are_wrapped():
    tok = FASTActionTokenizer(DynVLAConfig(**TINY))
    t = np.arange(1, 9) * 0.5
    unwrapped = np.stack([5 * t, np.zeros(8), np.pi - 0.2 + 0.05 * np.arange(1, 9)], 1)[None]  # passes +pi
    logged = unwrapped.copy()
    logged[..., 2] = np.angle(np.exp(1j * unwrapped[..., 2]))  # as logged: jumps from +pi to -pi
    assert np.abs(np.diff(logged[0, :, 2])).max() > 6
    np.testing.assert_allclose(pose_deltas(logged), pose_deltas(unwrapped), atol=1e-12)
    assert tok.encode(logged) == tok.encode(unwrapped)


def test_bpe_is_optional_and_fitted_on_the_training_split():
    config = DynVLAConfig(**{**TINY, "bpe": False})
    tok = FASTActionTokenizer.fit(config, synthetic_trajectories(config, 500))
    assert tok.vocab_size == 2 * config.max_coefficient + 1 and (tok.token_lengths() == 1).all()
    with_bpe = FASTActionTokenizer.fit(DynVLAConfig(**TINY), synthetic_trajectories(config, 500))
    traj = synthetic_trajectories(config, 50, seed=3)
    assert np.mean([len(s) for s in with_bpe.encode(traj)]) < np.mean([len(s) for s in tok.encode(traj)])


def test_stage2_fits_the_tokenizer_on_its_targets_once(backbone, dataset, tmp_path):
    planner = build_planner({"backbone": backbone, **TINY})
    assert planner.decoder.config.action_quantiles is None
    finetune(planner, dataset, {"max_steps": 2, "batch_size": 8, "progress": False, "device": "cpu",
                                "save_planner": True}, tmp_path)
    targets = np.stack([s[1].poses for s in dataset]).astype(np.float32).astype(np.float64)
    np.testing.assert_allclose(planner.decoder.config.action_quantiles, fit_quantiles(targets))
    loaded = build_planner({"pretrained": str(tmp_path / "planner"), "backbone": backbone})
    assert loaded.decoder.config.action_quantiles == planner.decoder.config.action_quantiles
    assert not loaded.decoder.fit_to_targets(torch.zeros(3, 8, 3))  # a fitted tokenizer is kept
    np.testing.assert_array_equal(loaded.plan(dataset[0][0]).poses, planner.plan(dataset[0][0]).poses)


def test_eoa_ends_decoding_and_trailing_coefficients_are_zero(backbone, dataset):
    torch.manual_seed(0)
    planner = build_planner({"backbone": backbone, **TINY})
    dec = planner.decoder
    smooth = np.stack([5.0 * np.arange(1, 9) * 0.5, np.zeros(8), np.zeros(8)], 1)[None]
    ids = dec.tokenizer.encode(smooth)[0]
    assert sum(dec.tokenizer.token_lengths()[ids]) < 24  # trailing zero coefficients are not written
    np.testing.assert_allclose(dec.tokenizer.decode([ids]), dec.tokenizer.from_coefficients(
        dec.tokenizer.to_coefficients(smooth)), atol=1e-12)
    with torch.no_grad():
        dec.lm_bias[dec.eoa_id] = 1e4  # a decoder that ends at once
    tokens = dec.decode_tokens(*decoder_inputs(planner, dataset[:3]))
    assert tokens.shape == (3, 1) and (tokens == dec.eoa_id).all()
    poses = dec.predict(*decoder_inputs(planner, dataset[:3]))
    np.testing.assert_allclose(poses.numpy(), dec.tokenizer.from_coefficients(np.zeros((3, 24))), atol=1e-5)


def test_original_preset_flags_and_swiglu(backbone, dataset):
    cfg = DynVLAConfig.original()
    assert not cfg.cv_prefix and cfg.ffn_type == "swiglu" and cfg.normalization == "quantile" and cfg.bpe
    assert cfg.dynamics_transitions == 2
    planner = build_planner({"backbone": backbone, **TINY, "ffn_type": "swiglu", "cv_prefix": False})
    dec = planner.decoder
    ffn = dec.layers[0].ffn
    assert ffn.gate.weight.shape == (128, 64) and ffn.up.weight.shape == (128, 64) and ffn.down.weight.shape == (64, 128)
    assert dec.prefix_len == 3 and isinstance(dec.norm, torch.nn.RMSNorm)
    assert dec.predict(*decoder_inputs(planner, dataset[:2])).shape == (2, 8, 3)
    assert build_planner({"backbone": backbone, **TINY}).decoder.prefix_len == 5


@pytest.mark.parametrize("ffn_type", ["gelu", "swiglu"])
def test_kv_cached_decoding_gives_the_same_tokens(backbone, dataset, ffn_type):
    torch.manual_seed(2)
    planner = build_planner({"backbone": backbone, **TINY, "ffn_type": ffn_type})
    with torch.no_grad():
        planner.decoder.token_emb.weight.normal_(0, 0.5)  # a decoder that writes long, varied sequences
    inputs = decoder_inputs(planner, dataset[:8])
    cached = planner.decoder.decode_tokens(*inputs, use_cache=True)
    full = planner.decoder.decode_tokens(*inputs, use_cache=False)
    assert cached.shape[1] > 3 and torch.equal(cached, full)


def test_rl_samples_and_their_log_probabilities(backbone, dataset):
    torch.manual_seed(0)
    planner = build_planner({"backbone": backbone, **TINY})
    dec = planner.decoder
    inputs = decoder_inputs(planner, dataset[:2])
    poses, tokens = dec.rl_sample(*inputs, group=4)
    assert poses.shape == (8, 8, 3) and torch.isfinite(poses).all() and tokens.shape[0] == 8
    logp = dec.rl_log_prob(*inputs, tokens)
    assert logp.shape == tokens.shape and torch.isfinite(logp).all() and (logp <= 0).all()
    assert (logp[tokens == dec.pad_id] == 0).all()
    # greedy tokens are the mode of the constrained distribution step by step
    greedy = dec.decode_tokens(*inputs)
    lp_greedy = dec.rl_log_prob(*inputs, greedy)
    assert (lp_greedy[:, 0] >= logp.view(2, 4, -1)[:, :, 0].max(1).values - 1e-5).all()
