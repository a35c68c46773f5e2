"""Stage 2: only the decoder trains, the backbone stays bitwise unchanged, the feature cache is exact to its storage
(float16 rounding; int8: tests/recipe/test_feature_cache.py), and cached training follows live training."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from geovla_core import (
    ConfigError,
    DatasetError,
    Trajectory,
    VLAPlanner,
    images_to_tensor,
    stack_inputs,
)
from geovla_core.recipe.feature_cache import FeatureCache
from geovla_core.recipe.lora import FrozenParameterError
from geovla_core.recipe.stage2 import finetune, load_stage2_config
from geovla_core.testing import TinyBackbone, planning_dataset, torch_threads


class Decoder(nn.Module):
    num_poses, interval_s = 8, 0.5

    def __init__(self, d: int = 16):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(d + 12 + 4 + 4, 64), nn.GELU(), nn.Linear(64, 24))

    def predict(self, features, history, ego_state, command):
        x = torch.cat([features.mean_pool(), history.flatten(1) / 10, ego_state / 10,
                       nn.functional.one_hot(command, 4).float()], 1)
        return self.net(x).view(-1, 8, 3) * 10

    def loss(self, features, history, ego_state, command, target):
        return nn.functional.smooth_l1_loss(self.predict(features, history, ego_state, command), target)


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


@pytest.fixture
def data():
    return planning_dataset(24, seed=0)


@pytest.fixture
def planner():
    torch.manual_seed(0)
    return VLAPlanner(TinyBackbone(16), Decoder())


CFG = {"epochs": 20, "batch_size": 8, "progress": False, "optim": {"lr": 3e-3, "warmup_steps": 2}}


def test_only_the_decoder_trains_and_the_loss_falls(planner, data, tmp_path):
    bb_before = {k: v.clone() for k, v in planner.backbone.state_dict().items()}
    dec_before = {k: v.clone() for k, v in planner.decoder.state_dict().items()}
    result = finetune(planner, data, CFG, tmp_path)
    for k, v in planner.backbone.state_dict().items():
        assert torch.equal(v, bb_before[k]), k
    assert any(not torch.equal(v, dec_before[k]) for k, v in planner.decoder.state_dict().items())
    losses = [r["loss"] for r in result.history]
    assert len(losses) == result.steps == 60
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])
    assert not any(p.requires_grad for p in planner.backbone.parameters())
    assert result.samples_per_s > 0 and (tmp_path / "metrics.jsonl").is_file()
    assert isinstance(planner.plan(data[0][0]), Trajectory)


def test_feature_cache_matches_live_features_and_is_reused(planner, data, tmp_path):
    cfg = {**CFG, "max_steps": 3, "cache": {"enabled": True, "dir": str(tmp_path / "cache"), "dtype": "float16"}}
    first = finetune(planner, data, cfg, tmp_path / "a")
    cache = FeatureCache(tmp_path / "cache")
    assert len(cache) == len(data)
    files = sum(f.stat().st_size for f in (tmp_path / "cache").iterdir())
    assert first.cache_bytes == cache.nbytes == files and first.cache_build_s is not None
    inputs = [s[0] for s in data[:5]]
    live = planner.backbone.encode(images_to_tensor(stack_inputs(inputs)["images"]), planner.prompts(inputs))
    cached = cache.get(range(5))
    for i in range(5):
        want = live.hidden_states[i][live.attention_mask[i].bool()]
        got = cached.hidden_states[i][cached.attention_mask[i].bool()]
        torch.testing.assert_close(got, want, atol=2e-2, rtol=1e-3)  # float16 rounding only
    # same backbone and data: reused, not rebuilt
    second = finetune(planner, data, cfg, tmp_path / "b")
    assert second.cache_build_s is None
    # a changed backbone invalidates the cache
    with torch.no_grad():
        planner.backbone.conv[0].weight.add_(0.1)
    third = finetune(planner, data, cfg, tmp_path / "c")
    assert third.cache_build_s is not None


@pytest.mark.parametrize("storage", [{"dtype": "float16"}, {"dtype": "int8", "int8_scales": "token"},
                                     {"dtype": "int8", "int8_scales": "channel"}])
def test_cached_and_live_training_agree(data, tmp_path, storage):
    results = []
    for enabled in (False, True):
        torch.manual_seed(0)
        p = VLAPlanner(TinyBackbone(16), Decoder())
        results.append(finetune(p, data, {**CFG, "epochs": 5, "cache": {"enabled": enabled, **storage}},
                                tmp_path / str(enabled)))
    live, cached = ([r["loss"] for r in res.history] for res in results)
    np.testing.assert_allclose(cached, live, rtol=2e-2, atol=1e-3)


def test_a_cache_stored_otherwise_than_asked_is_rebuilt(planner, data, tmp_path):
    cfg = {**CFG, "max_steps": 1, "cache": {"enabled": True, "dir": str(tmp_path / "cache"), "dtype": "float16"}}
    assert finetune(planner, data, cfg, tmp_path / "a").cache_build_s is not None
    assert FeatureCache(tmp_path / "cache").storage == ("float16", None)
    int8 = {**cfg, "cache": {**cfg["cache"], "dtype": "int8", "int8_scales": "token"}}
    assert finetune(planner, data, int8, tmp_path / "b").cache_build_s is not None
    assert FeatureCache(tmp_path / "cache").storage == ("int8", "token")
    assert finetune(planner, data, int8, tmp_path / "c").cache_build_s is None  # same storage: reused


def test_a_decoder_that_touches_the_backbone_is_caught(planner, data, tmp_path):
    class Sneaky(Decoder):
        def __init__(self, backbone):
            super().__init__()
            self.__dict__["bb"] = backbone  # not a submodule: hidden from parameters()

        def loss(self, *args):
            with torch.no_grad():
                self.bb.conv[0].bias.add_(1e-3)
            return super().loss(*args)

    planner.decoder = Sneaky(planner.backbone)
    with pytest.raises(FrozenParameterError, match=r"conv\.0\.bias"):
        finetune(planner, data, {**CFG, "max_steps": 2}, tmp_path)


def test_a_decoder_sharing_backbone_weights_is_refused(planner, data, tmp_path):
    planner.decoder.shared = planner.backbone.embed
    with pytest.raises(FrozenParameterError, match="shares parameters"):
        finetune(planner, data, CFG, tmp_path)


def test_bad_samples_and_config_give_clear_errors(planner, data, tmp_path):
    with pytest.raises(DatasetError, match="planning sample 1"):
        finetune(planner, [data[0], ("x", 1)], CFG, tmp_path)
    with pytest.raises(ConfigError, match="batchsize"):
        load_stage2_config({"batchsize": 4})
    with pytest.raises(ConfigError, match="batch_size"):
        load_stage2_config({}, ["batch_size=0"])
    short = [(data[0][0], Trajectory(np.zeros((4, 3))))]
    with pytest.raises(DatasetError, match="4 poses"):
        finetune(planner, short, CFG, tmp_path)


def test_truncated_cache_is_detected(planner, data, tmp_path):
    finetune(planner, data, {**CFG, "max_steps": 1, "cache": {"enabled": True, "dir": str(tmp_path / "c"),
                                                           "dtype": "float16"}}, tmp_path)
    feats = tmp_path / "c" / "features.f16"
    feats.write_bytes(feats.read_bytes()[:-10])
    with pytest.raises(DatasetError, match="features.f16"):
        FeatureCache(tmp_path / "c")
