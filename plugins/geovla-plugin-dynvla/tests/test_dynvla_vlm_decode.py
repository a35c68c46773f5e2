"""DynVLA decoding with the VLM itself (``decode_with_backbone``): the backbone's LLM continues the prompt with
the FAST action (and dynamics) tokens as new rows of its vocabulary; stage 2 trains exactly psi (those rows and
the conditioning MLPs), every backbone weight bitwise unchanged. Tiny LLaVA-style backbones built from configs."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from geovla_plugin_dynvla import DynVLAPlanner, build_planner
from safetensors.torch import load_file

from geovla_core import ConfigError, InvalidPlan, Trajectory
from geovla_core.recipe.stage2 import finetune
from geovla_core.saving import WEIGHTS_FILE
from geovla_core.testing import PlannerTests, decoder_inputs, planning_dataset

pytest.importorskip("geovla_adapter_hf")
from geovla_adapter_hf import build_tiny_backbone  # noqa: E402

TINY_HF = dict(image_size=32, patch_size=8, vision_hidden=32, llm_hidden=64, layers=2, vocab_size=512)
PSI = {"history_mlp.0.weight", "history_mlp.0.bias", "history_mlp.2.weight", "history_mlp.2.bias",
       "state_mlp.0.weight", "state_mlp.0.bias", "state_mlp.2.weight", "state_mlp.2.bias", "command_emb.weight",
       "embed_rows.weight", "head_rows.weight"}


def tiny_llava(seed: int = 0):
    return build_tiny_backbone("llava", corpus=["turn left at the junction"], seed=seed, **TINY_HF).eval()


class TestDynvlaVLMDecoding(PlannerTests, plugin="geovla_plugin_dynvla.plugin", planner="dynvla",
                            config={"decode_with_backbone": True}):
    """The shared planner tests (contract, save/load, stage 2 with the backbone bitwise unchanged, apply) with
    the VLM decoding: on a tiny LLaVA-style backbone, the shared suite's pure-torch one has no LLM."""

    @pytest.fixture
    def tiny_backbone(self):
        return tiny_llava()


@pytest.fixture(scope="module")
def backbone():
    return tiny_llava()


@pytest.fixture(scope="module")
def samples():
    return planning_dataset(12, seed=1)


def _planner(backbone, **extra):
    torch.manual_seed(0)
    return build_planner({"backbone": backbone, "decode_with_backbone": True, **extra}).eval()


def test_psi_is_the_new_rows_and_the_conditioning(backbone):
    dec = _planner(backbone).decoder
    assert {n for n, _ in dec.named_parameters()} == PSI
    backbone_ids = {id(p) for p in backbone.parameters()}
    assert not any(id(p) in backbone_ids for p in dec.parameters())
    assert dec.embed_rows.weight.shape == dec.head_rows.weight.shape == (dec.total_vocab, backbone.hidden_size)
    assert dec.vocab_offset == backbone.lm_vocab_size == backbone.lm_input_embeddings().weight.shape[0]


@pytest.mark.parametrize("dynamics", [0, 1])
def test_shapes_vocabulary_and_cached_equals_uncached(backbone, samples, dynamics):
    planner = _planner(backbone, dynamics_transitions=dynamics)
    dec = planner.decoder
    x = decoder_inputs(planner, samples[:4])
    tokens = dec.decode_tokens(*x)
    dyn = None if dec.last_dynamics is None else dec.last_dynamics - dec.dyn_base
    assert tokens.shape[0] == 4 and tokens.shape[1] <= dec.max_action_tokens + 1
    assert torch.equal(tokens, dec.decode_tokens(*x, use_cache=False))
    torch.manual_seed(3)
    sampled = dec.decode_tokens(*x, group=2, sample=True)
    torch.manual_seed(3)
    assert torch.equal(sampled, dec.decode_tokens(*x, group=2, sample=True, use_cache=False))
    ids = dec.vocabulary_ids(tokens)
    v = backbone.lm_vocab_size
    assert ((ids >= v) & (ids < v + dec.total_vocab)).all()  # rows of the backbone's (extended) vocabulary
    real = tokens[tokens < dec.pad_id]
    assert dec.is_action[real].all()
    assert (tokens.eq(dec.eoa_id).sum(1) == 1).all()  # every row ends with <EOA>
    if dynamics:
        assert dyn.shape == (4, 8) and (dyn[:, :4] < 64).all() and (dyn[:, 4:] >= 64).all()
    poses = dec.predict(*x)
    assert poses.shape == (4, 8, 3) and torch.isfinite(poses).all()


def test_the_first_token_is_the_argmax_over_the_whole_extended_vocabulary(backbone, samples):
    """Decoding is constrained decoding over the backbone's vocabulary plus the new rows: the LLM's hidden state
    after <BOA>, through its own LM head and the new rows, masked to the allowed rows, picks the decoded token."""
    planner = _planner(backbone, cv_prefix=False)
    dec = planner.decoder
    feats, hist, ego, cmd = decoder_inputs(planner, samples[:3])
    first = dec.decode_tokens(feats, hist, ego, cmd)[:, 0]
    with torch.no_grad():
        prefix = dec._prefix(hist, ego, cmd)
        boa = dec.embed_rows(torch.full((3, 1), dec.boa_id))
        k = feats.lm_inputs.shape[1]
        lengths = feats.attention_mask.sum(1)
        pos = torch.cat([torch.arange(k).expand(3, -1), lengths[:, None] + torch.arange(prefix.shape[1] + 1)], 1)
        mask = torch.cat([feats.attention_mask, torch.ones(3, prefix.shape[1] + 1, dtype=torch.long)], 1)
        hidden, _ = backbone.lm_forward(torch.cat([feats.lm_inputs, prefix, boa], 1), mask, pos)
        logits = torch.cat([backbone.lm_output_embeddings()(hidden[:, -1]), dec.head_rows(hidden[:, -1])], -1)
    allowed = torch.zeros(logits.shape[-1], dtype=torch.bool)
    allowed[backbone.lm_vocab_size:] = dec._allowed(torch.tensor(dec.config.num_coefficients))
    assert torch.equal(logits.masked_fill(~allowed, float("-inf")).argmax(-1), dec.vocabulary_ids(first))


def _psi(dec) -> set[str]:
    return PSI | {f"decoder_lora.{i}.{w}" for i in range(len(dec.decoder_lora)) for w in ("A", "B")}


@pytest.mark.parametrize("lora", [0, 4])
def test_stage2_trains_exactly_psi_and_round_trips(backbone, samples, tmp_path, lora):
    planner = _planner(backbone, decoder_lora_rank=lora)
    dec = planner.decoder
    psi = _psi(dec)
    assert {n for n, _ in dec.named_parameters()} == psi and len(dec.decoder_lora) == (14 if lora else 0)
    frozen = {k: v.clone() for k, v in backbone.state_dict().items()}
    psi0 = {k: v.clone() for k, v in dec.state_dict().items()}
    seen: list[set[str]] = []
    loss_fn = dec.loss

    def recording_loss(*a, **k):  # which parameters stage 2 has set trainable while it trains
        seen.append({n for n, p in dec.named_parameters() if p.requires_grad})
        assert not any(p.requires_grad for p in backbone.parameters())
        return loss_fn(*a, **k)

    dec.loss = recording_loss
    res = finetune(planner, samples, {"epochs": 6, "batch_size": 6, "progress": False, "device": "cpu",
                                      "optim": {"lr": 5e-3}, "cache": {"enabled": True}}, tmp_path)
    del dec.loss
    assert res.trainable_parameters == sum(p.numel() for p in dec.parameters())
    assert seen and all(s == psi for s in seen)
    for k, v in backbone.state_dict().items():
        assert torch.equal(v, frozen[k]), f"backbone weight {k} changed in stage 2"
    assert all(not torch.equal(v, psi0[k]) for k, v in dec.state_dict().items() if k in psi)
    losses = [r["loss"] for r in res.history]
    assert losses[-1] < losses[0], losses
    assert set(load_file(str(res.planner_dir / WEIGHTS_FILE))) == psi  # psi only, no backbone weight
    lora_hooks = [n for n, m in backbone.named_modules() if isinstance(m, torch.nn.Linear) and m._forward_hooks]
    assert lora_hooks == []  # the decoder-LoRA acts only while the decoder runs the LLM
    loaded = DynVLAPlanner.from_pretrained(res.planner_dir, backbone=backbone)
    assert loaded.decoder.vlm and loaded.decoder.backbone_lm is backbone
    for inp, _ in samples[:3]:
        np.testing.assert_array_equal(loaded.plan(inp).poses, planner.plan(inp).poses)
    again = DynVLAPlanner.from_pretrained(res.planner_dir)  # with the backbone saved beside it
    np.testing.assert_allclose(again.plan(samples[0][0]).poses, planner.plan(samples[0][0]).poses, atol=1e-6)


def test_plan_batch_is_finite_and_a_replaced_backbone_decodes(backbone, samples):
    planner = _planner(backbone)
    plans = planner.plan_batch([s[0] for s in samples[:5]])
    assert all(isinstance(p, Trajectory) and p.poses.shape == (8, 3) and np.isfinite(p.poses).all() for p in plans)
    assert not any(isinstance(p, InvalidPlan) for p in plans)
    other = tiny_llava(seed=1)
    planner.backbone = other  # as apply() puts Phi* in: the decoder now runs Phi*'s LLM
    assert planner.decoder.backbone_lm is other


def test_rl_log_probs_flow_into_psi_only(backbone, samples):
    # the backbone frozen as the RL trainer holds it (recipe/rl.py), not as an earlier test of this module (stage 2)
    # happened to leave the shared fixture: alone or in another order it was still trainable and this failed
    trainable = [p.requires_grad for p in backbone.parameters()]
    backbone.requires_grad_(False)
    try:
        planner = _planner(backbone)
        dec = planner.decoder
        x = decoder_inputs(planner, samples[:2])
        torch.manual_seed(0)
        poses, tokens = dec.rl_sample(*x, group=3)
        assert poses.shape == (6, 8, 3) and torch.isfinite(poses).all()
        logp = dec.rl_log_prob(*x, tokens)
        assert logp.shape == tokens.shape and torch.isfinite(logp).all() and (logp <= 0).all()
        logp.sum().backward()
        # embed_rows feed the LLM's input: its gradient has come back through the frozen LLM
        assert dec.head_rows.weight.grad is not None and dec.embed_rows.weight.grad is not None
        assert all(p.grad is None for p in backbone.parameters())
    finally:
        for p, flag in zip(backbone.parameters(), trainable):
            p.requires_grad_(flag)


def test_a_backbone_without_an_llm_decoder_is_named(samples):
    from geovla_core.testing import TinyBackbone

    with pytest.raises(ConfigError, match="option 'decode_with_backbone'.*backbone 'geovla-test-tiny'") as err:
        _planner(TinyBackbone(family="geovla-test-tiny"))
    assert "\n" not in str(err.value)
    qwen = build_tiny_backbone("qwen2-vl", corpus=[], seed=0, image_size=32, patch_size=8, llm_hidden=64,
                               vision_hidden=32, layers=1)
    with pytest.raises(ConfigError, match="backbone 'qwen2-vl' cannot .*M-RoPE"):
        _planner(qwen)


def test_decoder_lora_changes_the_llm_only_while_decoding(backbone, samples):
    planner = _planner(backbone, decoder_lora_rank=4)
    dec = planner.decoder
    x = decoder_inputs(planner, samples[:3])
    plain = dec.decode_tokens(*x)
    torch.manual_seed(1)
    for update in dec.decoder_lora:
        torch.nn.init.normal_(update.B, std=0.5)
    adapted = dec.decode_tokens(*x)
    assert not torch.equal(plain, adapted) and torch.equal(adapted, dec.decode_tokens(*x, use_cache=False))
    with torch.no_grad():  # the backbone itself (encode, F) is untouched by the decoder's LoRA
        torch.testing.assert_close(decoder_inputs(planner, samples[:3])[0].hidden_states, x[0].hidden_states,
                                   atol=0, rtol=0)
    with pytest.raises(ConfigError, match="decoder_lora_rank.*decode_with_backbone"):
        build_planner({"backbone": backbone, "decoder_lora_rank": 4})
