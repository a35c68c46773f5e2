"""Batches for stage 1: collation of Geo-QA items, the held-out split and the per-rank batch order.

A dataset is any sequence of dicts with ``image`` ((H, W, 3) uint8), ``question``, ``answer``,
``text`` (= answer) and ``category``, e.g. :class:`geovla_core.qa.dataset.GeoQADataset`.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import DistributedSampler

from ..errors import DatasetError, ValidationError

REQUIRED_KEYS = ("image", "question", "answer", "text")


def collate(items: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Stack items into ``images`` (B, 3, H, W) float in [0, 1] (resized to the first item's size if they
    differ) and lists of ``questions``, ``answers``, ``texts``, ``categories``."""
    tensors = []
    for k, item in enumerate(items):
        missing = [key for key in REQUIRED_KEYS if key not in item]
        if missing:
            raise DatasetError(f"stage-1 sample {item.get('id', k)!r} lacks field(s) {', '.join(missing)}")
        img = np.asarray(item["image"])
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise DatasetError(f"stage-1 sample {item.get('id', k)!r}: field 'image' must be (H, W, 3) uint8, "
                               f"got {img.dtype} {img.shape}")
        tensors.append(torch.from_numpy(np.array(img, copy=True)).permute(2, 0, 1).float().div_(255.0))
    size = tensors[0].shape[-2:]
    tensors = [t if t.shape[-2:] == size else
               F.interpolate(t[None], size=tuple(size), mode="bilinear", align_corners=False, antialias=True)[0]
               for t in tensors]
    return {
        "images": torch.stack(tensors),
        "questions": [str(i["question"]) for i in items],
        "answers": [str(i["answer"]) for i in items],
        "texts": [str(i["text"]) for i in items],
        "categories": [str(i.get("category", "")) for i in items],
    }


def split_indices(n: int, eval_size: int, seed: int) -> tuple[list[int], list[int]]:
    """(train, held-out) index lists: a seeded random ``eval_size`` subset is held out."""
    if eval_size >= n:
        raise ValidationError(f"data.eval_size={eval_size} leaves no training sample out of {n}")
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(seed + 7919)).tolist()
    return sorted(perm[eval_size:]), sorted(perm[:eval_size])


class BatchPlan:
    """Which dataset indices rank ``rank`` uses in global micro-batch ``m`` (any m, so resuming is a lookup).

    Each epoch is one ``DistributedSampler`` shuffle (seed + epoch) over the training indices; rank r's
    k-th chunk of ``batch_size / world`` indices and the other ranks' k-th chunks together are exactly
    the k-th ``batch_size`` block of the single-process order, so N processes see the same global
    batches as one.
    """

    def __init__(self, train_indices: Sequence[int], batch_size: int, world: int, rank: int, seed: int):
        if batch_size % world:
            raise ValidationError(f"data.batch_size={batch_size} must be divisible by the {world} processes")
        self.indices = list(train_indices)
        self.local = batch_size // world
        self.sampler = DistributedSampler(self.indices, num_replicas=world, rank=rank, shuffle=True, seed=seed,
                                          drop_last=True)
        self.per_epoch = len(self.sampler) // self.local
        if self.per_epoch == 0:
            raise ValidationError(f"{len(self.indices)} training samples are fewer than one batch of {batch_size}")
        self._epoch, self._order = -1, []

    def batch(self, micro_batch: int) -> tuple[int, list[int]]:
        epoch, pos = divmod(micro_batch, self.per_epoch)
        if epoch != self._epoch:
            self.sampler.set_epoch(epoch)
            self._order, self._epoch = list(self.sampler), epoch
        chunk = self._order[pos * self.local:(pos + 1) * self.local]
        return epoch, [self.indices[i] for i in chunk]
