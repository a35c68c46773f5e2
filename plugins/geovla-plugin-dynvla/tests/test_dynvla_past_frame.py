"""DynVLA's two input images (``past_frame``): the front camera at t - 1 s and at t, both through the same
backbone, the decoder cross-attending to both frames' tokens; stage 2 with the int8 per-channel feature cache,
save / load of the flag, and the one-line errors."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from geovla_plugin_dynvla import DynVLAConfig, DynVLAPlanner, build_planner
from geovla_plugin_dynvla.processing_dynamics import past_front_frame

from geovla_core import ConfigError, ValidationError, input_frames
from geovla_core.recipe.feature_cache import FeatureCache
from geovla_core.recipe.stage2 import finetune
from geovla_core.testing import decoder_inputs

SIZES = dict(d_model=32, num_layers=1, num_heads=2, ffn_dim=64, vocab_size=700, max_coefficient=300)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    from geovla_core.testing import scene_dataset

    return scene_dataset(tmp_path_factory.mktemp("past_frame_scenes"), n=8, seed=0)


def test_the_flag_and_the_presets():
    assert DynVLAConfig().past_frame is False and DynVLAConfig.original().past_frame is True
    with pytest.raises(ConfigError, match="'past_frame' must be true or false"):
        DynVLAConfig(past_frame="yes")


def test_two_frame_conditioning_shapes_and_the_earlier_frame_matters(scenes, backbone):
    torch.manual_seed(0)
    one = build_planner({"backbone": backbone, **SIZES})
    two = build_planner({"backbone": backbone, **SIZES, "past_frame": True})
    assert input_frames(one) == (0.0,) and input_frames(two) == (-1.0, 0.0)
    assert not hasattr(one.decoder, "frame_emb") and two.decoder.frame_emb.weight.shape == (2, 32)
    view = scenes.with_input_frames(input_frames(two))
    samples = [view[i].input for i in range(4)]
    # the t - 1 s frame is the plugin's own past_front_frame of the scene (the dataset renders at 32 x 64)
    np.testing.assert_array_equal(samples[0].past_images[0], past_front_frame(view.scene(0)))
    f1 = decoder_inputs(one, samples)[0]
    f2, hist, ego, cmd = decoder_inputs(two, samples)
    assert f1.frame_ids is None and f2.frame_ids.shape == f2.attention_mask.shape
    assert torch.equal(f2.attention_mask.sum(1), 2 * f1.attention_mask.sum(1))  # both frames' tokens
    kv, mask = two.decoder._memory(f2)
    assert kv[0][0].shape[2] == f2.hidden_states.shape[1] and mask.shape[-1] == f2.hidden_states.shape[1]
    target = torch.from_numpy(np.stack([view[i].expert.poses for i in range(4)])).float()
    assert torch.isfinite(two.decoder.loss(f2, hist, ego, cmd, target))
    assert two.decoder.predict(f2, hist, ego, cmd).shape == (4, 8, 3)
    # the decoder reads the earlier frame: another t - 1 s image changes its logits
    other = [replace(x, past_images=(np.full_like(x.image, 255),)) for x in samples]
    g2 = decoder_inputs(two, other)[0]
    logit = lambda f: two.decoder._forward(two.decoder._prefix(hist, ego, cmd), 0, two.decoder._memory(f))  # noqa: E731
    assert not torch.allclose(logit(f2), logit(g2))
    with pytest.raises(ValidationError, match="carry no frame_ids"):
        two.decoder.predict(f1, hist, ego, cmd)


def test_stage2_caches_both_frames_and_save_load_keeps_the_flag(scenes, backbone, tmp_path):
    torch.manual_seed(0)
    planner = build_planner({"backbone": backbone, **SIZES, "past_frame": True})
    res = finetune(planner, scenes, {"max_steps": 6, "batch_size": 4, "progress": False, "device": "cpu",
                                     "cache": {"enabled": True, "dtype": "int8", "int8_scales": "channel"}}, tmp_path)
    cache = FeatureCache(tmp_path / "feature_cache")
    assert cache.frame_ids is not None and set(np.unique(cache.frame_ids)) == {0, 1}
    assert cache.storage == ("int8", "channel")
    live = decoder_inputs(planner, [scenes.with_input_frames((-1.0, 0.0))[i].input for i in range(2)])[0]
    got = cache.get([0, 1])
    assert torch.equal(got.attention_mask.sum(1), live.attention_mask.sum(1))
    assert torch.equal(got.frame_ids * got.attention_mask, live.frame_ids * live.attention_mask)
    loaded = DynVLAPlanner.from_pretrained(res.planner_dir, backbone=backbone)
    assert loaded.decoder.config.past_frame is True and input_frames(loaded) == (-1.0, 0.0)
    x = scenes.with_input_frames((-1.0, 0.0))[1].input
    np.testing.assert_array_equal(loaded.plan(x).poses, planner.plan(x).poses)
    # the same run with the current image only keys its cache apart (never reads the two-frame cache)
    torch.manual_seed(0)
    single = build_planner({"backbone": backbone, **SIZES})
    finetune(single, scenes, {"max_steps": 2, "batch_size": 4, "progress": False, "device": "cpu", "save_planner": False,
                              "cache": {"enabled": True, "dir": str(tmp_path / "feature_cache")}}, tmp_path / "one")
    assert FeatureCache(tmp_path / "feature_cache").frame_ids is None


def test_scenes_without_past_agents_are_refused_in_one_line(scenes, backbone, tmp_path):
    old = [replace(scenes[i], scene=replace(scenes.scene(i), past_agents=None)) for i in range(2)]

    class Old(list):  # a dataset of scenes written before past agents were stored, able to render frames
        def with_input_frames(self, frames, who):
            from geovla_core.scenes.input_frames import with_input_frames

            return [replace(s, input=with_input_frames(s.input, s.scene, frames, scenes.camera, who)) for s in self]

    planner = build_planner({"backbone": backbone, **SIZES, "past_frame": True})
    with pytest.raises(ValidationError, match="planner 'dynvla' reads the front image at -1 s.*no past agent states") as e:
        finetune(planner, Old(old), {"max_steps": 1, "progress": False, "device": "cpu"}, tmp_path)
    assert "\n" not in str(e.value)


def test_vlm_decoding_with_the_past_frame_needs_a_one_sequence_backbone():
    pytest.importorskip("geovla_adapter_hf")
    from geovla_adapter_hf import build_tiny_backbone

    llava = build_tiny_backbone("llava", corpus=["go"], seed=0, image_size=32, patch_size=8, vision_hidden=32,
                                llm_hidden=64, layers=2, vocab_size=512)
    with pytest.raises(ConfigError, match="past_frame with decode_with_backbone needs a backbone encoding both "
                                          "frames in one prompt sequence .* backbone 'llava' does not"):
        build_planner({"backbone": llava, **SIZES, "past_frame": True, "decode_with_backbone": True})
