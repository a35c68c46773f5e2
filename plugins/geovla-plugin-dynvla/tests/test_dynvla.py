from __future__ import annotations

import numpy as np
import pytest
import torch
from geovla_plugin_dynvla import DynVLAConfig, DynVLAPlanner, FASTActionTokenizer, build_planner, synthetic_trajectories
from geovla_plugin_dynvla import plugin as dynvla_plugin

from geovla_core import ConfigError, Trajectory, check_planner, get_registry
from geovla_core.plugins import GeovlaPluginManager
from geovla_core.testing import decoder_inputs

TINY = dict(d_model=64, num_layers=2, num_heads=4, ffn_dim=128, vocab_size=700, max_coefficient=300)


def batch(planner, samples):
    target = torch.from_numpy(np.stack([s[1].poses for s in samples])).float()
    return (*decoder_inputs(planner, samples), target)


def test_fast_tokenizer_reconstruction_error_is_small_and_compresses():
    config = DynVLAConfig(**TINY)
    tok = FASTActionTokenizer(config)
    held_out = synthetic_trajectories(config, 400, seed=123)
    ids = tok.encode(held_out)
    rec = tok.decode(ids)
    pos_err = np.linalg.norm(rec[..., :2] - held_out[..., :2], axis=-1)
    head_err = np.abs(rec[..., 2] - held_out[..., 2])
    # scale 10 on quantile-normalised deltas: a step of 1/10 of half the 1-99 % range, accumulated over 8 deltas
    assert pos_err.mean() < 0.5 and pos_err.max() < 1.5, (pos_err.mean(), pos_err.max())
    assert head_err.mean() < 0.05 and head_err.max() < 0.15, (head_err.mean(), head_err.max())
    assert np.mean([len(s) for s in ids]) < 0.5 * config.num_coefficients  # BPE merges actually compress


def test_tokenizer_rejects_bad_shapes():
    tok = FASTActionTokenizer(DynVLAConfig(**TINY))
    with pytest.raises(Exception, match="shape"):
        tok.encode(np.zeros((2, 5, 3)))
    with pytest.raises(Exception, match="covers"):
        tok.decode([[int(tok.token_lengths().argmax())] * 25])


def test_config_errors_name_the_field(backbone):
    with pytest.raises(ConfigError, match="d_modle"):
        build_planner({"backbone": backbone, "d_modle": 8})
    with pytest.raises(ConfigError, match="num_heads"):
        build_planner({"backbone": backbone, "d_model": 30, "num_heads": 4})
    with pytest.raises(ConfigError, match="'preset' must be 'tiny' or 'original'"):
        build_planner({"backbone": backbone, "preset": "huge"})


@pytest.mark.parametrize("bias_to", ["eoa", "pad", "boa", "longest", "random"])
def test_decoding_always_yields_a_valid_trajectory(backbone, dataset, bias_to):
    torch.manual_seed(1)
    planner = build_planner({"backbone": backbone, **TINY})
    dec = planner.decoder
    with torch.no_grad():
        if bias_to != "random":
            target = {"eoa": dec.eoa_id, "pad": dec.pad_id, "boa": dec.boa_id,
                      "longest": int(dec.token_len[: dec.pad_id].argmax())}[bias_to]
            dec.lm_bias[target] = 1e4  # an adversarial decoder that always wants this token
        else:
            dec.token_emb.weight.normal_(0, 5.0)
    poses = dec.predict(*batch(planner, dataset[:6])[:4])
    assert poses.shape == (6, 8, 3) and torch.isfinite(poses).all()
    traj = planner.plan(dataset[0][0])
    assert isinstance(traj, Trajectory) and traj.num_poses == 8 and traj.interval_s == 0.5


def test_loss_falls_and_predictions_approach_the_expert(backbone, dataset):
    torch.manual_seed(0)
    planner = build_planner({"backbone": backbone, **TINY})
    check_planner(planner)
    feats, hist, ego, cmd, target = batch(planner, dataset)
    opt = torch.optim.AdamW(planner.decoder.parameters(), lr=2e-3)
    with torch.no_grad():
        first = planner.decoder.loss(feats, hist, ego, cmd, target).item()
        err0 = (planner.decoder.predict(feats, hist, ego, cmd) - target)[..., :2].norm(dim=-1).mean().item()
    for _ in range(150):
        loss = planner.decoder.loss(feats, hist, ego, cmd, target)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        last = planner.decoder.loss(feats, hist, ego, cmd, target).item()
        err = (planner.decoder.predict(feats, hist, ego, cmd) - target)[..., :2].norm(dim=-1).mean().item()
    assert last < 0.3 * first, (first, last)
    assert err < 0.5 * err0 and err < 3.0, (err0, err)


def test_save_load_round_trip_gives_identical_outputs(backbone, dataset, backbone_family, tmp_path):
    torch.manual_seed(0)
    planner = build_planner({"backbone": backbone, **TINY})
    with torch.no_grad():
        planner.decoder.token_emb.weight.normal_(0, 1.0)
    planner.save_pretrained(tmp_path / "p")
    assert (tmp_path / "p" / "decoder.safetensors").is_file()
    loaded = get_registry("planner").get("dynvla")({"pretrained": str(tmp_path / "p")})
    assert isinstance(loaded, DynVLAPlanner)
    for inp, _ in dataset[:4]:
        np.testing.assert_array_equal(planner.plan(inp).poses, loaded.plan(inp).poses)
    again = DynVLAPlanner.from_pretrained(tmp_path / "p", backbone=backbone)
    np.testing.assert_array_equal(planner.plan(dataset[5][0]).poses, again.plan(dataset[5][0]).poses)


def test_load_errors_name_the_file(tmp_path, backbone):
    with pytest.raises(ConfigError, match="geovla_planner.json"):
        DynVLAPlanner.from_pretrained(tmp_path, backbone=backbone)
    (tmp_path / "geovla_planner.json").write_text('{"planner": "recogdrive", "format_version": 1}')
    with pytest.raises(ConfigError, match="'planner'"):
        DynVLAPlanner.from_pretrained(tmp_path, backbone=backbone)


def test_plugin_registers_the_planner_through_the_hook():
    pm = GeovlaPluginManager()
    pm.register(dynvla_plugin, "dynvla")
    assert pm.failures == []
    assert "dynvla" in pm.registry("planner")
    assert pm.registry("planner").get("dynvla").resolve() == build_planner


def test_original_sizes_are_accepted_by_config():
    cfg = DynVLAConfig.original()
    assert (cfg.d_model, cfg.num_layers, cfg.vocab_size) == (4096, 32, 2048)


def test_corrupt_saved_files_name_the_file(backbone, tmp_path):
    planner = build_planner({"backbone": backbone, **TINY})
    planner.save_pretrained(tmp_path / "p", save_backbone=False)
    with pytest.raises(ConfigError, match="backbone was not saved"):
        DynVLAPlanner.from_pretrained(tmp_path / "p")
    (tmp_path / "p" / "action_tokenizer.json").write_text("{not json")
    with pytest.raises(ConfigError, match="action_tokenizer.json"):
        DynVLAPlanner.from_pretrained(tmp_path / "p", backbone=backbone)
    (tmp_path / "p" / "decoder.safetensors").write_bytes(b"garbage")
    with pytest.raises(ConfigError, match="decoder.safetensors"):
        DynVLAPlanner.from_pretrained(tmp_path / "p", backbone=backbone)
