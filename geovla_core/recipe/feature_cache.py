"""An on-disk cache of the frozen backbone's hidden states for stage 2.

Stage 2 freezes Phi*, so F = Phi*(I, P) is the same every epoch: computing it once and reading it back
replaces the most expensive part of every training step. ReCogDrive caches full-precision padded
states (1-2 TB for navtrain); here only the *valid* tokens are stored, samples back to back, in one flat
file that is memory-mapped for reading, in one of two storages (``cache.dtype``):

* ``float16``: the states rounded to float16 (``features.f16``, 2 bytes per value);
* ``int8``: symmetric absmax int8 (``features.i8``, 1 byte per value) with float16 scales
  (``scales.f16``), ``x ~ q * s`` with ``s = max|x| / 127`` over a vector, as the vector-wise
  quantisation of LLM.int8 / bitsandbytes does it. ``cache.int8_scales`` picks the vector:

  - ``token``: one scale per token (over its ``d_h`` channels), ``scales.f16`` shaped ``(total_tokens,)``;
    2 extra bytes per token;
  - ``channel``: one scale per channel over the tokens of each written batch of samples (a *block*),
    ``scales.f16`` shaped ``(blocks, d_h)`` and ``blocks.npy`` the blocks' first samples; ``2 d_h``
    extra bytes per block.

  The error of every value is at most half a step, ``s / 2`` (``max|x| / 254`` of its vector).

Files::

    features.f16 | features.i8   (total_tokens, d_h)
    scales.f16, blocks.npy       int8 only (see above)
    offsets.npy                  (N + 1,) int64: sample i is rows offsets[i]:offsets[i+1]
    frame_ids.u8                 (total_tokens,) uint8, only for a planner reading several front frames
                                 (``BackboneOutput.frame_ids``: the input frame of each token; both frames'
                                 tokens of a sample are its rows, quantised together)
    meta.json                    format_version, sizes, dtype, int8_scales, and the key (backbone + data
                                 fingerprint) the cache was built for

Format version 1 (float16 only, written before int8 existed) is read as it is; any other version or
storage is refused with a one-line error naming the file. Batches are dequantised on load into the
caller's dtype and re-padded on the right; a decoder that respects ``attention_mask`` (as the contract
requires) sees the same valid tokens as from the live backbone, up to the storage's rounding.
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

FEATURES = {"float16": "features.f16", "int8": "features.i8"}
SCALES = "scales.f16"
BLOCKS = "blocks.npy"
FRAME_IDS = "frame_ids.u8"
OFFSETS = "offsets.npy"
META = "meta.json"
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)  # 1: float16 only, same files
DTYPES = tuple(FEATURES)
INT8_SCALES = ("token", "channel")
OWNED = (*FEATURES.values(), SCALES, BLOCKS, OFFSETS, META, FRAME_IDS)
_FP16_MAX = 65504.0
_FP16_TINY = 2.0 ** -24  # smallest positive float16: the floor of a scale, so an all-zero vector divides safely
_NP_DTYPE = {"float16": np.float16, "int8": np.int8}


# ------------------------------------------------------------------ quantisation
def quantize_int8(x: torch.Tensor, dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Symmetric absmax int8 along ``dim``: ``(q int8, s float16)`` with ``x ~ q * s``, ``|x - q s| <= s / 2``.

    ``s = max|x| / 127`` over ``dim`` (kept as a size-1 dimension), rounded to float16 first so that the
    stored scale is the one the values were divided by."""
    x = x.float()
    if x.shape[dim] == 0:  # no values along dim (a block of samples without valid tokens): any scale will do
        shape = list(x.shape)
        shape[dim] = 1
        return x.to(torch.int8), torch.ones(shape, dtype=torch.float16)
    scale = (x.abs().amax(dim=dim, keepdim=True) / 127.0).clamp_min(_FP16_TINY).half()
    if not torch.isfinite(scale).all():
        raise ValidationError(f"hidden state magnitude {float(x.abs().max()):.3g} overflows the float16 scale of "
                              f"an int8 feature cache; disable the feature cache (cache.enabled=false)")
    q = torch.round(x / scale.float()).clamp_(-127, 127).to(torch.int8)
    return q, scale


def dequantize_int8(q: np.ndarray | torch.Tensor, scale: np.ndarray | torch.Tensor) -> torch.Tensor:
    """``q * scale`` in float32 (``scale`` broadcast against ``q``)."""
    return torch.as_tensor(q).float() * torch.as_tensor(scale).float()


# ------------------------------------------------------------------ reading
class FeatureCache:
    """Read side: ``cache.get(indices, device, dtype) -> BackboneOutput`` (right-padded), ``cache.nbytes``."""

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
        if not isinstance(self.meta, dict):
            raise DatasetError(f"{meta_path}: expected a JSON object")
        for key in ("format_version", "num_samples", "hidden_size", "total_tokens", "key"):
            if key not in self.meta:
                raise DatasetError(f"{meta_path}: field '{key}' is missing")
        rebuild = f"delete {self.root} (stage 2 rebuilds it) or run stage 2 with cache.reuse=false"
        version = self.meta["format_version"]
        if version not in READABLE_VERSIONS:
            raise DatasetError(f"{meta_path}: feature cache format_version {version!r}, this geovla reads "
                               f"{', '.join(map(str, READABLE_VERSIONS))}; {rebuild}")
        self.dtype = str(self.meta.get("dtype", "float16"))
        if self.dtype not in DTYPES or (version == 1 and self.dtype != "float16"):
            raise DatasetError(f"{meta_path}: field 'dtype' is {self.dtype!r}, expected one of "
                               f"{', '.join(DTYPES)}; {rebuild}")
        self.int8_scales = self.meta.get("int8_scales") if self.dtype == "int8" else None
        if self.dtype == "int8" and self.int8_scales not in INT8_SCALES:
            raise DatasetError(f"{meta_path}: field 'int8_scales' is {self.int8_scales!r}, expected one of "
                               f"{', '.join(INT8_SCALES)}; {rebuild}")
        n, d, total = int(self.meta["num_samples"]), int(self.meta["hidden_size"]), int(self.meta["total_tokens"])
        self.hidden_size = d
        self.offsets = self._load_npy(OFFSETS, (n + 1,))
        if int(self.offsets[0]) != 0 or int(self.offsets[-1]) != total or (np.diff(self.offsets) < 0).any():
            raise DatasetError(f"{self.root / OFFSETS}: expected {n + 1} non-decreasing offsets from 0 to {total}")
        self.features = self._map(FEATURES[self.dtype], _NP_DTYPE[self.dtype], (total, d))
        self.scales = self.blocks = None
        if self.int8_scales == "token":
            self.scales = self._map(SCALES, np.float16, (total,))
        elif self.int8_scales == "channel":
            num_blocks = int(self.meta.get("num_blocks", -1))
            self.blocks = self._load_npy(BLOCKS, (num_blocks,))
            if num_blocks < (1 if n else 0) or (n and (int(self.blocks[0]) != 0 or (np.diff(self.blocks) <= 0).any()
                                                      or int(self.blocks[-1]) >= n)):
                raise DatasetError(f"{self.root / BLOCKS}: expected {num_blocks} increasing block starts from 0 "
                                   f"below {n}; {rebuild}")
            self.scales = self._map(SCALES, np.float16, (num_blocks, d))
        self.frame_ids = self._map(FRAME_IDS, np.uint8, (total,)) if self.meta.get("frame_ids") else None

    def _load_npy(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        path = self.root / name
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise DatasetError(f"{path}: unreadable ({exc}); the cache is incomplete, rebuild it") from None
        if arr.shape != shape or arr.dtype.kind not in "iu":
            raise DatasetError(f"{path}: shape {arr.shape} {arr.dtype}, expected {shape} integers; "
                               f"the cache is incomplete, rebuild it")
        return arr.astype(np.int64)

    def _map(self, name: str, dtype, shape: tuple[int, ...]) -> np.ndarray:
        path = self.root / name
        expected = int(np.prod(shape)) * np.dtype(dtype).itemsize
        actual = path.stat().st_size if path.is_file() else None
        if actual != expected:
            raise DatasetError(f"{path}: {'missing' if actual is None else f'{actual} bytes'}, expected {expected} "
                               f"({' x '.join(map(str, shape))} x {np.dtype(dtype).name}); "
                               f"the cache is incomplete, rebuild it")
        if expected == 0:
            return np.zeros(shape, dtype)
        return np.memmap(path, dtype=dtype, mode="r", shape=shape)

    def __len__(self) -> int:
        return int(self.meta["num_samples"])

    @property
    def key(self) -> str:
        return str(self.meta["key"])

    @property
    def storage(self) -> tuple[str, str | None]:
        """``(dtype, int8_scales)`` as written: ``("float16", None)``, ``("int8", "token")``, ..."""
        return self.dtype, self.int8_scales

    @property
    def files(self) -> list[Path]:
        names = [FEATURES[self.dtype], OFFSETS, META]
        names += [SCALES] if self.dtype == "int8" else []
        names += [BLOCKS] if self.int8_scales == "channel" else []
        names += [FRAME_IDS] if self.frame_ids is not None else []
        return [self.root / n for n in names]

    @property
    def nbytes(self) -> int:
        """Bytes on disk (features, scales, offsets, metadata)."""
        return sum(f.stat().st_size for f in self.files)

    def rows(self, i: int) -> np.ndarray:
        """Sample ``i``'s valid tokens, dequantised: ``(tokens, d_h)`` float32."""
        a, b = int(self.offsets[i]), int(self.offsets[i + 1])
        if self.dtype == "float16":
            return np.asarray(self.features[a:b], dtype=np.float32)
        q = np.asarray(self.features[a:b], dtype=np.float32)
        if self.int8_scales == "token":
            return q * np.asarray(self.scales[a:b], dtype=np.float32)[:, None]
        block = int(np.searchsorted(self.blocks, i, side="right")) - 1
        return q * np.asarray(self.scales[block], dtype=np.float32)[None, :]

    def get(self, indices: Sequence[int], device: torch.device | str = "cpu",
            dtype: torch.dtype = torch.float32) -> BackboneOutput:
        """Samples ``indices`` as one right-padded batch, dequantised into ``dtype`` on ``device``."""
        indices = [int(i) for i in indices]
        spans = [int(self.offsets[i + 1] - self.offsets[i]) for i in indices]
        width = max([1, *spans])
        hidden = np.zeros((len(indices), width, self.hidden_size), dtype=np.float32)
        mask = np.zeros((len(indices), width), dtype=np.int64)
        frames = None if self.frame_ids is None else np.zeros((len(indices), width), dtype=np.int64)
        for row, i in enumerate(indices):
            hidden[row, : spans[row]] = self.rows(i)
            mask[row, : spans[row]] = 1
            if frames is not None:
                frames[row, : spans[row]] = self.frame_ids[int(self.offsets[i]):int(self.offsets[i + 1])]
        return BackboneOutput(torch.from_numpy(hidden).to(device=device, dtype=dtype),
                              torch.from_numpy(mask).to(device),
                              frame_ids=None if frames is None else torch.from_numpy(frames).to(device))


# ------------------------------------------------------------------ writing
def build_feature_cache(directory: str | os.PathLike, batches: Iterable[tuple[Sequence[int], BackboneOutput]],
                        num_samples: int, hidden_size: int, key: str,
                        on_batch: Callable[[int], None] | None = None, *, dtype: str = "float16",
                        int8_scales: str = "token") -> FeatureCache:
    """Write the cache from ``(indices, features)`` batches covering samples ``0..num_samples-1`` in order.

    ``dtype``: ``"float16"`` or ``"int8"`` (with ``int8_scales`` ``"token"`` or ``"channel"``; see the module
    docstring); stage 2 passes ``cache.dtype`` and ``cache.int8_scales`` from its config. With channel
    scales each batch is one block. The cache is built in a temporary sibling and replaces ``directory``
    (an earlier cache) only when complete (:mod:`geovla_core.atomic`); an interrupted build leaves the
    earlier content untouched."""
    from ..atomic import AtomicDir

    if dtype not in DTYPES:
        raise ValidationError(f"feature cache dtype {dtype!r}: expected one of {', '.join(DTYPES)}")
    if dtype == "int8" and int8_scales not in INT8_SCALES:
        raise ValidationError(f"feature cache int8_scales {int8_scales!r}: expected one of {', '.join(INT8_SCALES)}")
    final = Path(directory)
    with AtomicDir(final, overwrite=True, owned=OWNED, what="feature cache") as out:
        _write_cache(out.path, batches, num_samples, hidden_size, key, on_batch, dtype,
                     int8_scales if dtype == "int8" else None)
    return FeatureCache(final)


def _write_cache(root: Path, batches, num_samples: int, hidden_size: int, key: str, on_batch,
                 dtype: str, int8_scales: str | None) -> None:
    offsets, block_starts = [0], []
    expected = 0
    with_frames: bool | None = None  # whether the batches carry frame_ids (all of them or none)
    with open(root / FEATURES[dtype], "wb") as fh, \
            (open(root / SCALES, "wb") if int8_scales else open(os.devnull, "wb")) as sh, \
            open(root / FRAME_IDS, "wb") as frames_fh:
        for indices, feats in batches:
            hs = feats.hidden_states.detach().float()
            mask = feats.attention_mask.bool()
            if with_frames is None:
                with_frames = feats.frame_ids is not None
            elif with_frames != (feats.frame_ids is not None):
                raise ValidationError("feature cache batches must all carry frame_ids or none")
            if with_frames:
                ids = feats.frame_ids.detach().cpu()
                if ids.shape != mask.shape or (ids[mask.cpu()] < 0).any() or (ids[mask.cpu()] > 255).any():
                    raise ValidationError(f"backbone frame_ids of shape {tuple(ids.shape)} do not match the attention "
                                          f"mask {tuple(mask.shape)} as indices 0..255")
                frames_fh.write(ids[mask.cpu()].to(torch.uint8).numpy().tobytes())
            if hs.shape[-1] != hidden_size:
                raise ValidationError(f"backbone returned hidden size {hs.shape[-1]}, declared {hidden_size}")
            rows = []
            for row, idx in enumerate(indices):
                if idx != expected:
                    raise ValidationError(f"feature cache batches must cover samples in order; got {idx}, expected {expected}")
                valid = hs[row][mask[row]]
                if not torch.isfinite(valid).all():
                    raise ValidationError(f"backbone hidden states of sample {idx} are not finite")
                if dtype == "float16":
                    peak = float(valid.abs().max()) if valid.numel() else 0.0
                    if peak > _FP16_MAX:
                        raise ValidationError(f"hidden state magnitude {peak:.3g} of sample {idx} overflows float16; "
                                              f"disable the feature cache (cache.enabled=false)")
                rows.append(valid)
                offsets.append(offsets[-1] + int(valid.shape[0]))
                expected += 1
            if not rows:
                continue
            block = torch.cat(rows).cpu()
            if dtype == "float16":
                fh.write(block.numpy().astype(np.float16).tobytes())
            else:
                q, scale = quantize_int8(block, dim=1 if int8_scales == "token" else 0)
                fh.write(q.numpy().tobytes())
                sh.write(scale.numpy().tobytes())
                if int8_scales == "channel":
                    block_starts.append(expected - len(rows))
            if on_batch:
                on_batch(len(indices))
    if expected != num_samples:
        raise ValidationError(f"feature cache got {expected} samples, expected {num_samples}")
    np.save(root / OFFSETS, np.asarray(offsets, dtype=np.int64))
    meta = {"format_version": FORMAT_VERSION, "num_samples": num_samples, "hidden_size": hidden_size,
            "total_tokens": offsets[-1], "dtype": dtype, "key": key}
    if int8_scales:
        meta["int8_scales"] = int8_scales
    if with_frames:
        meta["frame_ids"] = True
    else:
        (root / FRAME_IDS).unlink()
    if int8_scales == "channel":
        np.save(root / BLOCKS, np.asarray(block_starts, dtype=np.int64))
        meta["num_blocks"] = len(block_starts)
    (root / META).write_text(json.dumps(meta, indent=2))


def open_if_valid(directory: str | os.PathLike, key: str, dtype: str = "float16",
                  int8_scales: str = "token") -> FeatureCache | None:
    """The cache at ``directory`` if it exists, is complete, was built for ``key`` and is stored as asked
    (``dtype``, and ``int8_scales`` for int8); else None (stage 2 then rebuilds it)."""
    try:
        cache = FeatureCache(directory)
    except (DatasetError, OSError, ValueError):
        return None
    wanted = (dtype, int8_scales if dtype == "int8" else None)
    return cache if cache.key == key and cache.storage == wanted else None
