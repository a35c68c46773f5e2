"""The tiny builder (deterministic, fast) and stage 1 end to end on a tiny LLaVA: merged Phi* == LoRA model."""

from __future__ import annotations

import pytest
import torch

from geovla_adapter_hf import build_tiny_backbone, load_backbone, train_tokenizer
from geovla_core import ConfigError, get_registry
from geovla_core.recipe.synthetic import make_synthetic_geoqa


def test_tiny_builder_is_fast_deterministic_and_seeded(tmp_path):
    a = build_tiny_backbone("llava", tmp_path / "a", corpus=["left lane"], seed=3)
    # fast by size (0.6 M parameters, built in under a second), not by a wall-clock bound a busy machine can miss
    assert sum(p.numel() for p in a.model.parameters()) < 1_000_000
    b = build_tiny_backbone("llava", corpus=["left lane"], seed=3)
    c = build_tiny_backbone("llava", corpus=["left lane"], seed=4)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert any(not torch.equal(sa[k], sc[k]) for k in sa)
    assert (tmp_path / "a" / "model.safetensors").is_file() and load_backbone(tmp_path / "a").family == "llava"
    h = a.model.config.text_config.hidden_size
    assert h == 128 and a.model.config.vision_config.num_hidden_layers == 2


def test_tokenizer_is_trained_on_the_corpus_with_a_chat_template():
    tok = train_tokenizer(["roundabout roundabout roundabout"] * 20, "qwen2_vl", vocab_size=600)
    assert len(tok("roundabout", add_special_tokens=False)["input_ids"]) <= 2
    text = tok.apply_chat_template([{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": "q"}]}],
                                   tokenize=False, add_generation_prompt=True)
    assert "<|vision_start|><|image_pad|><|vision_end|>" in text and text.endswith("<|im_start|>assistant\n")
    assert tok.decode(tok("2.5 m", add_special_tokens=False)["input_ids"]) == "2.5 m"


def test_factory_options_are_checked():
    factory = get_registry("backbone").get("llava")
    with pytest.raises(ConfigError, match="unknown option"):
        factory({"tiny": {}, "colour": "red"})
    with pytest.raises(ConfigError, match="exactly one"):
        factory({})
    with pytest.raises(ConfigError, match="not a local directory"):
        factory({"pretrained": "/nonexistent/model"})
    tiny = factory({"tiny": {"seed": 1, "image_size": 64}})
    assert tiny.family == "llava"


def test_stage1_on_tiny_llava_merged_equals_lora(tmp_path):
    from peft import PeftModel

    from geovla_core.recipe.stage1 import pretrain

    data = make_synthetic_geoqa(40, seed=0, height=64, width=64)
    corpus = [d["answer"] for d in data] + [d["question"] for d in data]
    base = build_tiny_backbone("llava", tmp_path / "base", corpus=corpus, seed=0, image_size=64)
    cfg = {"max_steps": 4, "progress": False, "tensorboard": False, "checkpoint_every": 0,
           "lora": {"rank": 16, "dropout": 0.0}, "optim": {"lr": 5e-3, "warmup_steps": 1},
           "data": {"batch_size": 8, "eval_size": 8}}
    result = pretrain(base, data, cfg, tmp_path / "run")
    phi = result.backbone.eval()
    assert type(phi).__name__ == "LlavaBackbone" and not any("lora" in k for k in phi.state_dict())
    lora = PeftModel.from_pretrained(load_backbone(tmp_path / "base"), str(result.adapter_dir)).eval()
    images = torch.rand(2, 3, 64, 64, generator=torch.Generator().manual_seed(0))
    prompts = ["<image>\nAs an autonomous driving system, predict the trajectory", "turn right"]
    with torch.no_grad():
        merged_h = phi.encode(images, prompts).hidden_states
        lora_h = lora.base_model.model.encode(images, prompts).hidden_states
        base_h = load_backbone(tmp_path / "base").encode(images, prompts).hidden_states
        reloaded_h = load_backbone(result.merged_dir).encode(images, prompts).hidden_states
    assert (merged_h - lora_h).abs().max().item() < 1e-5
    assert (merged_h - reloaded_h).abs().max().item() < 1e-6
    assert (merged_h - base_h).abs().max().item() > 1e-4  # LoRA moved Phi
