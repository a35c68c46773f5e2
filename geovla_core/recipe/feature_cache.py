"""An on-disk cache of the frozen backbone's hidden states for stage 2.

Stage 2 freezes Phi*, so F = Phi*(I, P) is the same every epoch: computing it once and reading it back
replaces the most expensive part of every training step. ReCogDrive caches full-precision padded
states (1-2 TB for navtrain); here only the *valid* tokens are stored, in float16, in one flat file
that is memory-mapped for reading::

    features.f16   (total_tokens, d_h) float16, samples back to back
    offsets.npy    (N + 1,) int64: sample i is rows offsets[i]:offsets[i+1]
    meta.json      sizes, dtype, and the key (backbone + data fingerprint) the cache was built for

Batches are re-padded on the right; a decoder that respects ``attention_mask`` (as the contract
requires) sees the same valid tokens as from the live backbone, rounded to float16.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np
import torch

from ..errors import DatasetError, ValidationError
from ..planner import BackboneOutput

FEATURES = "features.f16"
OFFSETS = "offsets.npy"
META = "meta.json"
FORMAT_VERSION = 1
_FP16_MAX = 65504.0


class FeatureCache:
    """Read side: ``cache.get(indices) -> BackboneOutput`` (float32, right-padded), ``cache.nbytes``."""

    def __init__(self, directory: str | os.PathLike) -> None:
        from ..atomic import check_complete

        self.root = Path(directory)
        check_complete(self.root, "feature cache")
        meta_path = self.root / META
        if not meta_path.is_file():
            raise DatasetError(f"{self.root}: not a feature cache (no {META})")
        try:
            self.meta = json.loads(meta_path.read_text())
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{meta_path}: invalid JSON at line {exc.lineno}: {exc.msg}") from None
        for key in ("format_version", "num_samples", "hidden_size", "total_tokens", "key"):
            if key not in self.meta:
                raise DatasetError(f"{meta_path}: field '{key}' is missing")
        if self.meta["format_version"] != FORMAT_VERSION:
            raise DatasetError(f"{meta_path}: format_version {self.meta['format_version']!r}, expected {FORMAT_VERSION}")
        self.offsets = np.load(self.root / OFFSETS)
        n, d, total = int(self.meta["num_samples"]), int(self.meta["hidden_size"]), int(self.meta["total_tokens"])
        if self.offsets.shape != (n + 1,) or int(self.offsets[-1]) != total:
            raise DatasetError(f"{self.root / OFFSETS}: expected {n + 1} offsets ending at {total}")
        expected = total * d * 2
        actual = (self.root / FEATURES).stat().st_size
        if actual != expected:
            raise DatasetError(f"{self.root / FEATURES}: {actual} bytes, expected {expected} "
                               f"({total} tokens x {d} x float16); the cache is incomplete, rebuild it")
        self.hidden_size = d
        self.features = np.memmap(self.root / FEATURES, dtype=np.float16, mode="r", shape=(max(total, 1), d)) \
            if total else np.zeros((0, d), np.float16)

    def __len__(self) -> int:
        return int(self.meta["num_samples"])

    @property
    def key(self) -> str:
        return str(self.meta["key"])

    @property
    def nbytes(self) -> int:
        """Bytes on disk (features + offsets + metadata)."""
        return sum((self.root / f).stat().st_size for f in (FEATURES, OFFSETS, META))

    def get(self, indices: Sequence[int], device: torch.device | str = "cpu") -> BackboneOutput:
        spans = [(int(self.offsets[i]), int(self.offsets[i + 1])) for i in indices]
        width = max(1, max(b - a for a, b in spans))
        hidden = np.zeros((len(spans), width, self.hidden_size), dtype=np.float32)
        mask = np.zeros((len(spans), width), dtype=np.int64)
        for row, (a, b) in enumerate(spans):
            hidden[row, : b - a] = self.features[a:b]
            mask[row, : b - a] = 1
        return BackboneOutput(torch.from_numpy(hidden).to(device), torch.from_numpy(mask).to(device))


def build_feature_cache(directory: str | os.PathLike, batches: Iterable[tuple[Sequence[int], BackboneOutput]],
                        num_samples: int, hidden_size: int, key: str,
                        on_batch: Callable[[int], None] | None = None) -> FeatureCache:
    """Write the cache from ``(indices, features)`` batches covering samples ``0..num_samples-1`` in order.

    The cache is built in a temporary sibling and replaces ``directory`` (an earlier cache) only when
    complete (:mod:`geovla_core.atomic`); an interrupted build leaves the earlier content untouched."""
    from ..atomic import AtomicDir

    final = Path(directory)
    with AtomicDir(final, overwrite=True, owned=(FEATURES, OFFSETS, META), what="feature cache") as out:
        _write_cache(out.path, batches, num_samples, hidden_size, key, on_batch)
    return FeatureCache(final)


def _write_cache(root: Path, batches, num_samples: int, hidden_size: int, key: str, on_batch) -> None:
    offsets = [0]
    expected = 0
    with open(root / FEATURES, "wb") as fh:
        for indices, feats in batches:
            hs = feats.hidden_states.detach().float()
            mask = feats.attention_mask.bool()
            if hs.shape[-1] != hidden_size:
                raise ValidationError(f"backbone returned hidden size {hs.shape[-1]}, declared {hidden_size}")
            for row, idx in enumerate(indices):
                if idx != expected:
                    raise ValidationError(f"feature cache batches must cover samples in order; got {idx}, expected {expected}")
                valid = hs[row][mask[row]]
                if not torch.isfinite(valid).all():
                    raise ValidationError(f"backbone hidden states of sample {idx} are not finite")
                peak = float(valid.abs().max()) if valid.numel() else 0.0
                if peak > _FP16_MAX:
                    raise ValidationError(f"hidden state magnitude {peak:.3g} of sample {idx} overflows float16; "
                                          f"disable the feature cache (cache.enabled=false)")
                fh.write(valid.cpu().numpy().astype(np.float16).tobytes())
                offsets.append(offsets[-1] + int(valid.shape[0]))
                expected += 1
            if on_batch:
                on_batch(len(indices))
    if expected != num_samples:
        raise ValidationError(f"feature cache got {expected} samples, expected {num_samples}")
    np.save(root / OFFSETS, np.asarray(offsets, dtype=np.int64))
    meta = {"format_version": FORMAT_VERSION, "num_samples": num_samples, "hidden_size": hidden_size,
            "total_tokens": offsets[-1], "dtype": "float16", "key": key}
    (root / META).write_text(json.dumps(meta, indent=2))


def open_if_valid(directory: str | os.PathLike, key: str) -> FeatureCache | None:
    """The cache at ``directory`` if it exists, is complete and was built for ``key``; else None."""
    try:
        cache = FeatureCache(directory)
    except (DatasetError, OSError, ValueError):
        return None
    return cache if cache.key == key else None
