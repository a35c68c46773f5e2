"""Stage 1 on a pure-torch toy backbone: what trains, what must not, what comes out."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))

from _stage1_toy import ToyBackbone, ToyDecoder, toy_config  # noqa: E402

from geovla_core.recipe.lora import FrozenParameterError, check_trainable  # noqa: E402
from geovla_core.recipe.stage1 import pretrain  # noqa: E402
from geovla_core.recipe.synthetic import make_synthetic_geoqa  # noqa: E402


@pytest.fixture(scope="module")
def data():
    return make_synthetic_geoqa(40, seed=2, height=32, width=32)


@pytest.fixture(autouse=True)
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def test_only_lora_and_heads_train_and_phi_star_comes_out(data, tmp_path):
    base = ToyBackbone(seed=0)
    original = {k: v.clone() for k, v in base.state_dict().items()}
    decoder = ToyDecoder()
    decoder_before = {k: v.clone() for k, v in decoder.state_dict().items()}
    result = pretrain(base, data, toy_config(max_steps=12, **{"optim.lr": 1e-2}), tmp_path, frozen=[decoder])

    phi = result.backbone
    assert type(phi) is ToyBackbone  # same class and interface as the input
    assert set(phi.state_dict()) == set(original)  # merged: no LoRA or head tensors left inside
    changed = [k for k in original if not torch.equal(original[k], phi.state_dict()[k])]
    assert set(changed) == {"vision_proj.weight", "vision_mlp.weight", "text_mlp.weight", "llm_mix.weight"}
    assert all(torch.equal(decoder_before[k], v) for k, v in decoder.state_dict().items())
    assert not any(p.requires_grad for p in decoder.parameters())

    steps = [r for r in result.history if "loss" in r]
    assert len(steps) == 12 and {"l_con", "l_qa", "lr", "grad_norm", "acc_i2t", "samples_per_s"} <= set(steps[0])
    assert steps[-1]["l_qa"] < steps[0]["l_qa"]
    assert (tmp_path / "metrics.jsonl").is_file() and (tmp_path / "adapter" / "adapter_config.json").is_file()
    assert (tmp_path / "merged" / "model.safetensors").is_file()
    assert result.trainable_parameters > 0 and "i2t_acc" in result.eval_after


def test_merged_phi_star_equals_the_lora_model(data, tmp_path):
    from peft import PeftModel

    result = pretrain(ToyBackbone(seed=0), data, toy_config(max_steps=5, **{"optim.lr": 2e-2}), tmp_path)
    lora_model = PeftModel.from_pretrained(ToyBackbone(seed=0), str(tmp_path / "adapter")).eval()
    images = torch.rand(3, 3, 32, 32, generator=torch.Generator().manual_seed(0))
    prompts = ["go straight", "turn left at the junction", "?"]
    with torch.no_grad():
        merged = result.backbone.eval().encode(images, prompts).hidden_states
        lora = lora_model.base_model.model.encode(images, prompts).hidden_states
        plain = ToyBackbone(seed=0).encode(images, prompts).hidden_states
    assert (merged - lora).abs().max().item() < 1e-5
    assert (merged - plain).abs().max().item() > 1e-3  # the adapter really changed Phi


def test_frozen_module_changed_during_training_is_caught(data, tmp_path):
    decoder = ToyDecoder()

    def tamper(step, record):
        if step == 2:
            with torch.no_grad():
                decoder.mlp.bias.add_(1.0)

    with pytest.raises(FrozenParameterError, match="frozen module ToyDecoder"):
        pretrain(ToyBackbone(), data, toy_config(max_steps=3), tmp_path, frozen=[decoder], callbacks=[tamper])


def test_check_trainable_rejects_other_parameters():
    p = torch.nn.Parameter(torch.zeros(2))
    with pytest.raises(FrozenParameterError, match="decoder.w"):
        check_trainable([("backbone.x.lora_A.default.weight", p), ("decoder.w", p)], ("heads.",))
    with pytest.raises(FrozenParameterError, match="no trainable"):
        check_trainable([("backbone.w", torch.nn.Parameter(torch.zeros(1), requires_grad=False))], ("heads.",))
    assert check_trainable([("heads.g_v.0.weight", p)], ("heads.",)) == 2


def test_seeded_runs_repeat_and_accumulation_runs(data, tmp_path):
    cfg = toy_config(max_steps=3, **{"lora.dropout": 0.1, "optim.grad_accum": 2})
    a = pretrain(ToyBackbone(), data, cfg, tmp_path / "a").backbone.state_dict()
    b = pretrain(ToyBackbone(), data, cfg, tmp_path / "b").backbone.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_bad_inputs_have_clear_errors(data, tmp_path):
    from geovla_core.errors import DatasetError, ValidationError

    with pytest.raises(ValidationError, match="fewer than one batch"):
        pretrain(ToyBackbone(), data[:12], toy_config(), tmp_path)
    broken = [dict(d) for d in data]
    del broken[5]["answer"]
    with pytest.raises(DatasetError, match="synthetic_00005.*answer"):
        pretrain(ToyBackbone(), broken, toy_config(max_steps=20, **{"data.eval_size": 2}), tmp_path)
