"""The stage-2 feature cache's storages: float16, int8 with per-token or per-channel absmax scales.

Reconstruction error is bounded by half a quantisation step of each vector, the int8 cache is at most 1/4 of
a float32 full-sequence cache, old caches are read and unknown ones refused in one line, interrupted builds
keep the previous cache, and stage 2 rebuilds a cache stored other than its config asks.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from geovla_core import ConfigError, DatasetError
from geovla_core.planner import BackboneOutput
from geovla_core.recipe.feature_cache import (FeatureCache, build_feature_cache, dequantize_int8, open_if_valid,
                                              quantize_int8)
from geovla_core.recipe.stage2 import load_stage2_config

D = 32
STORAGES = [("float16", "token"), ("int8", "token"), ("int8", "channel")]


def features(n: int = 10, seed: int = 0) -> list[torch.Tensor]:
    """Per-sample valid tokens with uneven lengths (one empty), token magnitudes over 3 decades, one outlier
    channel and one all-zero token: the cases a single scale per vector handles worst."""
    g = torch.Generator().manual_seed(seed)
    out = []
    for i in range(n):
        t = 0 if i == 3 else int(torch.randint(5, 40, (1,), generator=g))
        x = torch.randn(t, D, generator=g) * torch.logspace(-2, 1, t).unsqueeze(1) if t else torch.zeros(0, D)
        if t:
            x[:, 7] *= 20.0  # an outlier channel (LLM.int8's finding in activations)
            x[0] = 0.0
        out.append(x)
    return out


def batches(samples: list[torch.Tensor], size: int = 4, fail_at: int | None = None):
    for start in range(0, len(samples), size):
        if fail_at is not None and start >= fail_at:
            raise KeyboardInterrupt
        chunk = samples[start:start + size]
        width = max(1, max(len(x) for x in chunk))
        hs = torch.full((len(chunk), width, D), 123.0)  # padding: must never reach the cache
        mask = torch.zeros(len(chunk), width, dtype=torch.long)
        for row, x in enumerate(chunk):
            hs[row, : len(x)] = x
            mask[row, : len(x)] = 1
        yield list(range(start, start + len(chunk))), BackboneOutput(hs, mask)


def build(root, samples, dtype, scales, key="k", **kw):
    return build_feature_cache(root, batches(samples, **kw), len(samples), D, key, dtype=dtype, int8_scales=scales)


def step_bound(samples: list[torch.Tensor], scales: str, size: int = 4) -> list[torch.Tensor]:
    """Per-element bound of an int8 value's error: half a step s = max|x| / 127 of its vector (+ the float16
    rounding of s, which can push a value past 127 by 2^-11 of the step range)."""
    out = []
    for start in range(0, len(samples), size):
        block = samples[start:start + size]
        col = torch.cat(block).abs().amax(0, keepdim=True) if torch.cat(block).numel() else None
        for x in block:
            peak = x.abs().amax(1, keepdim=True) if scales == "token" else col.expand_as(x)
            out.append(peak.expand_as(x) / 254.0 * (1 + 2.0 ** -9) + 1e-12)
    return out


@pytest.mark.parametrize("scales", ["token", "channel"])
def test_int8_error_is_at_most_half_a_step_of_each_vector(tmp_path, scales):
    samples = features()
    cache = build(tmp_path / "c", samples, "int8", scales)
    assert cache.storage == ("int8", scales) and len(cache) == len(samples)
    got = cache.get(range(len(samples)))
    for i, (x, bound) in enumerate(zip(samples, step_bound(samples, scales))):
        row = got.hidden_states[i][got.attention_mask[i].bool()]
        assert row.shape == x.shape, i
        err = (row - x).abs()
        assert (err <= bound).all(), (i, float((err / bound).max()))
        assert (row[: min(1, len(x))] == 0).all()  # the all-zero token stays exactly zero
    # padding is re-added as zeros, whatever the backbone had there
    assert got.hidden_states[got.attention_mask == 0].abs().max() == 0


def test_int8_relative_error_on_gaussian_features_is_below_one_percent():
    x = torch.randn(2000, 128, generator=torch.Generator().manual_seed(1))
    for dim in (1, 0):
        q, s = quantize_int8(x, dim)
        assert q.dtype == torch.int8 and s.dtype == torch.float16
        rel = (dequantize_int8(q, s) - x).pow(2).mean().sqrt() / x.pow(2).mean().sqrt()
        assert rel < 0.01, (dim, float(rel))


def test_float16_storage_is_float16_rounding_only(tmp_path):
    samples = [x / 20 for x in features()]  # in float16's range
    got = build(tmp_path / "c", samples, "float16", "token").get(range(len(samples)))
    for i, x in enumerate(samples):
        torch.testing.assert_close(got.hidden_states[i, : len(x)], x.half().float(), atol=0, rtol=0)


def test_int8_cache_is_at_most_a_quarter_of_a_float32_full_sequence_cache(tmp_path):
    d, samples = 128, [torch.randn(200 - i % 3, 128) for i in range(64)]  # nearly full sequences, as in the benchmark
    tokens = sum(len(x) for x in samples)
    full = len(samples) * 200 * d * 4  # every sample padded to the longest, float32

    def encoded(size=32):
        for start in range(0, 64, size):
            chunk = samples[start:start + size]
            hs = torch.zeros(len(chunk), 200, d)
            mask = torch.zeros(len(chunk), 200, dtype=torch.long)
            for row, x in enumerate(chunk):
                hs[row, : len(x)], mask[row, : len(x)] = x, 1
            yield list(range(start, start + len(chunk))), BackboneOutput(hs, mask)

    ratio = {}
    for dtype, scales in STORAGES:
        cache = build_feature_cache(tmp_path / f"{dtype}_{scales}", encoded(), 64, d, "k", dtype=dtype,
                                    int8_scales=scales)
        assert cache.nbytes == sum(f.stat().st_size for f in (tmp_path / f"{dtype}_{scales}").iterdir())
        ratio[dtype, scales] = cache.nbytes / full
    small_files = 2048 / full  # offsets, blocks, meta.json
    assert tokens * d * 2 / full < ratio["float16", "token"] < tokens * d * 2 / full + small_files
    assert tokens * (d + 2) / full < ratio["int8", "token"] < tokens * (d + 2) / full + small_files
    assert ratio["int8", "channel"] < tokens * d / full + (2 * 2 * d) / full + small_files
    assert ratio["int8", "channel"] <= 0.25 < ratio["int8", "token"]  # per-token scales cost 2/d: over at d=128


def test_get_dequantises_into_the_requested_dtype(tmp_path):
    samples = features()
    for dtype, scales in STORAGES:
        out = build(tmp_path / f"{dtype}{scales}", samples, dtype, scales).get([2, 0], dtype=torch.bfloat16)
        assert out.hidden_states.dtype == torch.bfloat16 and out.attention_mask.dtype == torch.long
        assert out.attention_mask.sum(1).tolist() == [len(samples[2]), len(samples[0])]


def test_a_version_1_cache_is_read_as_written(tmp_path):
    """The layout geovla wrote before int8 existed (format_version 1, float16 only)."""
    samples = [x / 20 for x in features(4)]
    root = tmp_path / "v1"
    root.mkdir()
    flat = torch.cat(samples).half().numpy()
    (root / "features.f16").write_bytes(flat.tobytes())
    np.save(root / "offsets.npy", np.cumsum([0] + [len(x) for x in samples]).astype(np.int64))
    (root / "meta.json").write_text(json.dumps({"format_version": 1, "num_samples": 4, "hidden_size": D,
                                                "total_tokens": len(flat), "dtype": "float16", "key": "old"}))
    cache = FeatureCache(root)
    assert cache.storage == ("float16", None)
    for i, x in enumerate(samples):
        np.testing.assert_array_equal(cache.rows(i), x.half().float().numpy())
    assert open_if_valid(root, "old", "float16") is not None
    assert open_if_valid(root, "old", "int8", "token") is None  # asked for int8: stage 2 rebuilds


@pytest.mark.parametrize("edit, match", [
    ({"format_version": 3}, r"meta\.json: feature cache format_version 3, this geovla reads 1, 2; delete .*cache\.reuse=false"),
    ({"dtype": "bfloat16"}, r"meta\.json: field 'dtype' is 'bfloat16'"),
    ({"int8_scales": "group"}, r"meta\.json: field 'int8_scales' is 'group'"),
    ({"format_version": 1}, r"meta\.json: field 'dtype' is 'int8'"),  # version 1 had no int8: never misread
    ({"num_blocks": 5}, r"blocks\.npy: shape \(3,\) int64, expected \(5,\)"),
])
def test_an_unreadable_cache_is_refused_in_one_line(tmp_path, edit, match):
    root = tmp_path / "c"
    build(root, features(), "int8", "channel")
    meta = json.loads((root / "meta.json").read_text())
    (root / "meta.json").write_text(json.dumps({**meta, **edit}))
    with pytest.raises(DatasetError, match=match) as err:
        FeatureCache(root)
    assert "\n" not in str(err.value) and str(root) in str(err.value)
    assert open_if_valid(root, meta["key"], "int8", "channel") is None


@pytest.mark.parametrize("scales, victim", [("token", "scales.f16"), ("channel", "scales.f16"),
                                            ("token", "features.i8")])
def test_a_truncated_int8_file_is_refused(tmp_path, scales, victim):
    root = tmp_path / "c"
    build(root, features(), "int8", scales)
    (root / victim).write_bytes((root / victim).read_bytes()[:-2])
    with pytest.raises(DatasetError, match=victim.replace(".", r"\.") + r": \d+ bytes, expected .*rebuild it"):
        FeatureCache(root)


@pytest.mark.parametrize("dtype, scales", STORAGES)
def test_an_interrupted_build_keeps_the_previous_cache(tmp_path, dtype, scales):
    root = tmp_path / "c"
    samples = features()
    first = build(root, samples, "float16" if dtype == "int8" else "int8", "token", key="k1")
    before = first.get(range(len(samples))).hidden_states
    with pytest.raises(KeyboardInterrupt):
        build(root, samples, dtype, scales, key="k2", fail_at=8)
    cache = FeatureCache(root)
    assert cache.key == "k1" and [p.name for p in tmp_path.iterdir()] == ["c"]
    torch.testing.assert_close(cache.get(range(len(samples))).hidden_states, before, atol=0, rtol=0)


def test_the_storage_is_a_typed_config_option():
    cfg = load_stage2_config({}, ["cache.dtype=int8", "cache.int8_scales=channel"])
    assert (cfg.cache.dtype, cfg.cache.int8_scales) == ("int8", "channel")
    with pytest.raises(ConfigError, match="cache.dtype must be 'float16' or 'int8'"):
        load_stage2_config({"cache": {"dtype": "int4"}})
    with pytest.raises(ConfigError, match="cache.int8_scales"):
        load_stage2_config({}, ["cache.int8_scales=row"])
    with pytest.raises(ConfigError, match="cache.dtyp"):
        load_stage2_config({}, ["cache.dtyp=int8"])
