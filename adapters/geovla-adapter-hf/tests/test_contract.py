"""Every family passes the same Backbone contract tests on a tiny random model."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from geovla_adapter_hf import FAMILIES, build_tiny_backbone, load_backbone
from geovla_core import Backbone, ValidationError

VARIANTS = {
    "llava-clip-llama": ("llava", dict(vision="clip", llm="llama", image_size=64)),
    "llava-siglip-qwen2": ("llava", dict(vision="siglip", llm="qwen2", image_size=64)),
    "qwen2-vl": ("qwen2-vl", dict(image_size=64)),
    "qwen2.5-vl": ("qwen2.5-vl", dict(image_size=(64, 128))),
    "internvl": ("internvl", dict(image_size=64)),
}
CORPUS = ["the road curves to the left", "there are 3 lanes", "the ego vehicle is 2.5 m from the boundary"]


@pytest.fixture(scope="module", params=sorted(VARIANTS))
def backbone(request):
    family, kw = VARIANTS[request.param]
    return build_tiny_backbone(family, corpus=CORPUS, seed=0, **kw).eval()


def _images(n=2, h=48, w=80, seed=0):
    return torch.rand(n, 3, h, w, generator=torch.Generator().manual_seed(seed))


def test_protocol_and_shapes(backbone):
    assert isinstance(backbone, Backbone) and isinstance(backbone, nn.Module)
    with torch.no_grad():
        out = backbone.encode(_images(), ["<image>\nGo straight at the junction", "turn left"])
        pv = backbone.pool_vision(_images())
        pt = backbone.pool_text(["a lane", "the road curves to the left ahead"])
    b, k, d = out.hidden_states.shape
    assert (b, d) == (2, backbone.hidden_size) and out.attention_mask.shape == (2, k)
    lengths = out.attention_mask.sum(1)
    assert lengths[0] > lengths[1]  # the longer prompt has more valid tokens; the other is padded
    assert pv.shape == (2, backbone.vision_feature_dim) and pt.shape == (2, backbone.text_feature_dim)
    assert torch.isfinite(out.hidden_states).all() and torch.isfinite(pv).all() and torch.isfinite(pt).all()


def test_features_depend_on_the_image(backbone):
    with torch.no_grad():
        a = backbone.pool_vision(_images(seed=1))
        b = backbone.pool_vision(_images(seed=2))
        fa = backbone.encode(_images(seed=1), ["p", "p"]).hidden_states
        fb = backbone.encode(_images(seed=2), ["p", "p"]).hidden_states
    assert (a - b).abs().max() > 1e-4 and (fa - fb).abs().max() > 1e-4


def test_padding_is_masked(backbone):
    """A sample's pooled text and hidden states do not depend on what else is in the batch."""
    with torch.no_grad():
        alone = backbone.pool_text(["a lane"])
        padded = backbone.pool_text(["a lane", "the ego vehicle is 2.5 m from the boundary and 3 lanes"])[:1]
        img = _images(1)
        f_alone = backbone.encode(img, ["turn left"])
        f_batch = backbone.encode(torch.cat([img, _images(1, seed=5)]), ["turn left", "go straight " * 6])
    assert (alone - padded).abs().max() < 1e-4
    n = int(f_alone.attention_mask.sum())
    assert (f_alone.hidden_states[0, :n] - f_batch.hidden_states[0, :n]).abs().max() < 1e-4


def test_qa_loss_counts_answer_tokens_only_over_the_whole_batch(backbone):
    img = _images()
    with torch.no_grad():
        s0, n0 = backbone.qa_loss_terms(img[:1], ["how many lanes?"], ["3"])
        s1, n1 = backbone.qa_loss_terms(img[1:], ["where?"], ["the road curves to the left with 2.5 m"])
        both = backbone.qa_loss(img, ["how many lanes?", "where?"], ["3", "the road curves to the left with 2.5 m"])
        _, n_longq = backbone.qa_loss_terms(img[:1], ["how many lanes are there on this road, please?"], ["3"])
    assert n1 > n0 and n_longq == n0  # the question never counts; the answer (and end-of-turn) does
    assert both.item() == pytest.approx(((s0 + s1) / (n0 + n1)).item(), rel=1e-4)
    vocab = backbone.model.config.get_text_config().vocab_size
    assert 0.5 * torch.log(torch.tensor(float(vocab))) < both < 2 * torch.log(torch.tensor(float(vocab)))


def test_qa_loss_has_gradients(backbone):
    backbone.zero_grad()
    backbone.qa_loss(_images(), ["q", "q"], ["left", "right"]).backward()
    assert backbone.model.get_output_embeddings().weight.grad.abs().sum() > 0
    backbone.zero_grad()


def test_lora_targets_are_linear_layers_of_the_right_tower(backbone):
    targets = backbone.lora_targets()
    modules = dict(backbone.named_modules())
    assert targets.vision and targets.llm and not set(targets.vision) & set(targets.llm)
    assert all(isinstance(modules[n], nn.Linear) for n in targets.all)
    assert all(n.startswith("model." + type(backbone).vision_root + ".") for n in targets.vision)
    assert all(n.startswith("model.model.language_model.layers.") for n in targets.llm)
    assert not any("lm_head" in n or "projector" in n or "merger" in n for n in targets.all)


def test_save_and_load_through_the_registry(backbone, tmp_path):
    from geovla_core import get_registry
    from geovla_core.plugins import reset_plugin_manager

    backbone.save_pretrained(tmp_path)
    assert (tmp_path / "geovla_backbone.json").is_file()
    reset_plugin_manager()
    loaded = get_registry("backbone").get(backbone.family)({"pretrained": str(tmp_path)})
    again = load_backbone(tmp_path)
    assert type(loaded) is type(backbone) is type(again)
    with torch.no_grad():
        ref = backbone.encode(_images(), ["go", "stop here"]).hidden_states
        assert (loaded.encode(_images(), ["go", "stop here"]).hidden_states - ref).abs().max() < 1e-6
    other = next(f for f in FAMILIES if f != backbone.family)
    with pytest.raises(ValidationError, match="family"):
        FAMILIES[other].from_pretrained(tmp_path)


def test_hidden_layer_is_configurable(backbone):
    family, kw = next(v for v in VARIANTS.values() if v[0] == backbone.family)
    second = type(backbone)(backbone.model, backbone.tokenizer, backbone.image_spec, hidden_layer=-2)
    with torch.no_grad():
        last = backbone.encode(_images(), ["go", "go"]).hidden_states
        prev = second.encode(_images(), ["go", "go"]).hidden_states
    assert last.shape == prev.shape and (last - prev).abs().max() > 1e-3


def test_bad_input_is_a_clear_error(backbone):
    with pytest.raises(ValidationError, match=r"\(B, 3, H, W\)"):
        backbone.encode(torch.rand(2, 48, 80), ["a", "b"])
    with pytest.raises(ValidationError, match=r"\[0, 1\]"):
        backbone.pool_vision(torch.rand(1, 3, 8, 8) * 255)
    with pytest.raises(ValidationError, match="2 images but 1 prompts"):
        backbone.encode(_images(), ["only one"])
    with pytest.raises(ValidationError, match="answers"):
        backbone.qa_loss(_images(), ["a", "b"], ["x"])


def test_grid_pooling_concatenates_cell_means_of_the_token_grid(backbone):
    """``vision_pool="grid"``: per-cell means of the patch tokens in raster order; their mean is the plain
    mean when no CLS token is pooled, and the setting survives save/load."""
    grid = type(backbone)(backbone.model, backbone.tokenizer, backbone.image_spec, vision_pool="grid", pool_grid=2)
    assert grid.vision_feature_dim == 4 * backbone.vision_feature_dim
    images = _images(seed=3)
    with torch.no_grad():
        tokens = grid._vision_tokens(images)
        rows, cols = grid._token_grid()
        pooled = grid.pool_vision(images).view(2, -1, 2, 2)  # (B, C, gr, gc)
        patches = tokens[:, tokens.shape[1] - rows * cols:].reshape(2, rows, cols, -1)
    top_left = patches[:, : rows // 2, : cols // 2].mean(dim=(1, 2))
    assert torch.allclose(pooled[..., 0, 0], top_left, atol=1e-5)
    assert torch.allclose(pooled.mean(dim=(2, 3)), patches.mean(dim=(1, 2)), atol=1e-5)
    assert grid.geovla_meta()["vision_pool"] == "grid" and grid.geovla_meta()["pool_grid"] == [2, 2]


def test_grid_pooling_bad_settings_are_clear_errors(backbone):
    from geovla_core import ConfigError

    with pytest.raises(ConfigError, match="vision_pool"):
        type(backbone)(backbone.model, backbone.tokenizer, backbone.image_spec, vision_pool="max")
    with pytest.raises(ConfigError, match="pool_grid"):
        type(backbone)(backbone.model, backbone.tokenizer, backbone.image_spec, vision_pool="grid", pool_grid=[0, 2])
    fine = type(backbone)(backbone.model, backbone.tokenizer, backbone.image_spec, vision_pool="grid", pool_grid=64)
    with pytest.raises(ValidationError, match="finer than"):
        fine.pool_vision(_images())


def test_optional_lm_decoding_capability(backbone):
    """The LLM continues the prompt from encode()'s lm_inputs: the prompt alone reproduces F (last layer), and
    continuing with a key/value cache gives the hidden states of one full forward. A family without the
    capability (M-RoPE) is refused in one line naming it and the option."""
    from geovla_core import ConfigError, LanguageModelBackbone, require_lm_decoding

    if not backbone.lm_decoding:
        with pytest.raises(ConfigError, match=f"option 'decode_with_backbone'.*backbone '{backbone.family}'") as err:
            require_lm_decoding(backbone, "decode_with_backbone", "dynvla")
        assert "\n" not in str(err.value)
        return
    assert isinstance(require_lm_decoding(backbone, "decode_with_backbone", "dynvla"), LanguageModelBackbone)
    with torch.no_grad():
        out = backbone.encode(_images(), ["<image>\nGo straight at the junction", "turn left"])
        b, k, d = out.lm_inputs.shape
        assert (b, k, d) == out.hidden_states.shape
        lengths = out.attention_mask.sum(1)
        prompt_pos = torch.arange(k).expand(b, -1)
        h, cache = backbone.lm_forward(out.lm_inputs, out.attention_mask, prompt_pos)
        assert cache is None
        torch.testing.assert_close(h * out.attention_mask[..., None], out.hidden_states * out.attention_mask[..., None])
        x = torch.randn(b, 3, d, generator=torch.Generator().manual_seed(0)) * 0.1
        pos = torch.cat([prompt_pos, lengths[:, None] + torch.arange(3)], 1)
        mask = torch.cat([out.attention_mask, torch.ones(b, 3, dtype=out.attention_mask.dtype)], 1)
        full, _ = backbone.lm_forward(torch.cat([out.lm_inputs, x], 1), mask, pos)
        first, cache = backbone.lm_forward(torch.cat([out.lm_inputs, x[:, :1]], 1), mask[:, :k + 1], pos[:, :k + 1],
                                           use_cache=True)
        rest, cache = backbone.lm_forward(x[:, 1:], mask, pos[:, k + 1:], past_key_values=cache, use_cache=True)
        logits = backbone.lm_output_embeddings()(full)
    assert logits.shape == (b, k + 3, backbone.lm_vocab_size) and backbone.lm_input_embeddings().weight.shape[1] == d
    torch.testing.assert_close(torch.cat([first[:, -1:], rest], 1), full[:, k:], atol=1e-5, rtol=1e-4)
