"""A tiny pure-torch backbone satisfying geovla's Backbone contract, for the stage-1 recipe tests.

It keeps the core's tests independent of any adapter: vision = patch projection + MLP, text =
character embeddings + MLP, QA = next-character prediction conditioned on the pooled image.
"""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from geovla_core import BackboneOutput, LoraTargets

VOCAB = 128


def _chars(texts: Sequence[str], device) -> tuple[torch.Tensor, torch.Tensor]:
    width = max(1, max(len(t) for t in texts))
    ids = torch.zeros(len(texts), width, dtype=torch.long)
    mask = torch.zeros(len(texts), width, dtype=torch.long)
    for i, t in enumerate(texts):
        codes = [min(ord(c), VOCAB - 1) for c in t] or [0]
        ids[i, : len(codes)] = torch.tensor(codes)
        mask[i, : len(codes)] = 1
    return ids.to(device), mask.to(device)


class ToyBackbone(nn.Module):
    hidden_size = 32
    vision_feature_dim = 32
    text_feature_dim = 32

    def __init__(self, seed: int = 0):
        super().__init__()
        g = torch.Generator().manual_seed(seed)
        self.vision_proj = nn.Linear(3 * 8 * 8, 32)
        self.vision_mlp = nn.Linear(32, 32)
        self.embed = nn.Embedding(VOCAB, 32)
        self.text_mlp = nn.Linear(32, 32)
        self.llm_mix = nn.Linear(32, 32)
        self.lm_head = nn.Linear(32, VOCAB)
        with torch.no_grad():
            for p in self.parameters():
                p.copy_(torch.randn(p.shape, generator=g) * 0.2)

    def _vision(self, images: torch.Tensor) -> torch.Tensor:
        x = F.interpolate(images, size=(16, 16), mode="bilinear", align_corners=False)
        x = (x - 0.5) / 0.25
        patches = x.unfold(2, 8, 8).unfold(3, 8, 8).permute(0, 2, 3, 1, 4, 5).reshape(x.shape[0], 4, -1)
        return self.vision_mlp(torch.tanh(self.vision_proj(patches)))

    def _text(self, texts: Sequence[str]) -> tuple[torch.Tensor, torch.Tensor]:
        ids, mask = _chars(texts, self.embed.weight.device)
        return self.text_mlp(self.embed(ids)), mask

    def encode(self, images, prompts) -> BackboneOutput:
        v = self._vision(images)
        t, mask = self._text(prompts)
        h = self.llm_mix(torch.cat([v, t], 1))
        return BackboneOutput(h, torch.cat([torch.ones(v.shape[:2], dtype=mask.dtype, device=mask.device), mask], 1))

    def pool_vision(self, images):
        return self._vision(images).mean(1)

    def pool_text(self, texts):
        h, mask = self._text(texts)
        return BackboneOutput(self.llm_mix(h), mask).mean_pool()

    def qa_loss_terms(self, images, questions, answers):
        ids, mask = _chars(answers, self.embed.weight.device)
        ctx = self.pool_vision(images)[:, None, :]
        prev = torch.cat([torch.zeros_like(ids[:, :1]), ids[:, :-1]], 1)
        h = self.llm_mix(torch.tanh(self.text_mlp(self.embed(prev)) + ctx))
        nll = F.cross_entropy(self.lm_head(h).flatten(0, 1), ids.flatten(), reduction="none")
        return (nll * mask.flatten()).sum(), mask.sum()

    def qa_loss(self, images, questions, answers):
        s, n = self.qa_loss_terms(images, questions, answers)
        return s / n.clamp_min(1)

    def lora_targets(self) -> LoraTargets:
        return LoraTargets(vision=["vision_proj", "vision_mlp"], llm=["text_mlp", "llm_mix"])


class ToyDecoder(nn.Module):
    """Stands in for a planner's action decoder sharing the process with stage 1."""

    def __init__(self):
        super().__init__()
        self.mlp = nn.Linear(32, 24)


def toy_config(**overrides):
    cfg = {"seed": 0, "max_steps": 6, "progress": False, "tensorboard": False, "checkpoint_every": 0,
           "lora": {"rank": 4, "alpha": 8, "dropout": 0.0},
           "heads": {"dim": 16}, "optim": {"lr": 5e-3, "warmup_steps": 2},
           "data": {"batch_size": 8, "eval_size": 8}}
    for key, value in overrides.items():
        node = cfg
        *path, last = key.split(".")
        for p in path:
            node = node.setdefault(p, {})
        node[last] = value
    return cfg
