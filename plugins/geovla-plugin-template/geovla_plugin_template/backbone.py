"""A trivial vision-language backbone that still satisfies everything stage 1 needs.

Images go through four strided convolutions into a grid of tokens; text is split into words hashed
into a fixed vocabulary (no tokenizer files to ship). ``qa_loss`` is a real autoregressive loss:
each answer word is predicted from the pooled image, the question and the previous answer word.
"""

from __future__ import annotations

import re
import zlib
from typing import Any, Sequence

import torch
from torch import nn

from geovla_core import BackboneOutput, LoraTargets

_WORD = re.compile(r"[a-z]+|\d+(?:\.\d+)?|[^\sa-z\d]")
BOS, PAD = 0, 1


def hash_words(text: str, vocab_size: int) -> list[int]:
    """Words and numbers of ``text`` hashed (crc32, stable across runs) into ``[2, vocab_size)``."""
    return [2 + zlib.crc32(w.encode()) % (vocab_size - 2) for w in _WORD.findall(text.lower())]


class TinyConvBackbone(nn.Module):
    def __init__(self, hidden_size: int = 64, vocab_size: int = 4096, max_words: int = 96):
        super().__init__()
        self.hidden_size = self.vision_feature_dim = self.text_feature_dim = hidden_size
        self.vocab_size, self.max_words = vocab_size, max_words
        chans = [3, 16, 32, 48, hidden_size]
        self.vision = nn.Sequential(*[
            layer
            for i in range(4)
            for layer in (nn.Conv2d(chans[i], chans[i + 1], 3, stride=2, padding=1), nn.GELU())
        ])
        self.vision_proj = nn.Linear(hidden_size, hidden_size)
        self.embed = nn.Embedding(vocab_size, hidden_size, padding_idx=PAD)
        self.text_proj = nn.Linear(hidden_size, hidden_size)
        self.lm_head = nn.Linear(hidden_size, vocab_size)
        self.register_buffer("pixel_mean", torch.tensor([0.45, 0.45, 0.45]).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("pixel_std", torch.tensor([0.25, 0.25, 0.25]).view(1, 3, 1, 1), persistent=False)

    # ------------------------------------------------------------------ pieces
    def _vision_tokens(self, images: torch.Tensor) -> torch.Tensor:
        x = self.vision((images - self.pixel_mean) / self.pixel_std)  # (B, d, h, w)
        return self.vision_proj(x.flatten(2).transpose(1, 2))  # (B, h*w, d)

    def _ids(self, texts: Sequence[str]) -> tuple[torch.Tensor, torch.Tensor]:
        rows = [hash_words(t, self.vocab_size)[: self.max_words] or [PAD] for t in texts]
        width = max(len(r) for r in rows)
        ids = torch.full((len(rows), width), PAD, dtype=torch.long)
        for i, r in enumerate(rows):
            ids[i, : len(r)] = torch.tensor(r)
        return ids.to(self.embed.weight.device), ids.ne(PAD).to(self.embed.weight.device)

    def _text_tokens(self, texts: Sequence[str]) -> tuple[torch.Tensor, torch.Tensor]:
        ids, mask = self._ids(texts)
        return self.text_proj(self.embed(ids)), mask

    # --------------------------------------------------------------- the contract
    def encode(self, images: torch.Tensor, prompts: Sequence[str]) -> BackboneOutput:
        vis = self._vision_tokens(images)
        txt, tmask = self._text_tokens(prompts)
        vmask = torch.ones(vis.shape[:2], dtype=torch.bool, device=vis.device)
        return BackboneOutput(torch.cat([vis, txt], 1), torch.cat([vmask, tmask], 1).long())

    def pool_vision(self, images: torch.Tensor) -> torch.Tensor:
        return self._vision_tokens(images).mean(1)

    def pool_text(self, texts: Sequence[str]) -> torch.Tensor:
        tokens, mask = self._text_tokens(texts)
        m = mask.unsqueeze(-1).float()
        return (tokens * m).sum(1) / m.sum(1).clamp_min(1.0)

    def qa_loss(self, images: torch.Tensor, questions: Sequence[str], answers: Sequence[str]) -> torch.Tensor:
        context = self.pool_vision(images) + self.pool_text(questions)  # (B, d)
        ids, mask = self._ids(answers)
        prev = torch.cat([torch.full_like(ids[:, :1], BOS), ids[:, :-1]], 1)
        logits = self.lm_head(context.unsqueeze(1) + self.embed(prev))  # (B, L, V)
        nll = nn.functional.cross_entropy(logits.transpose(1, 2), ids, reduction="none")
        return (nll * mask).sum() / mask.sum().clamp_min(1)  # normalised by all answer tokens in the batch

    def lora_targets(self) -> LoraTargets:
        return LoraTargets(vision=["vision_proj"], llm=["text_proj"])


def build_backbone(config: dict[str, Any] | None = None) -> TinyConvBackbone:
    """The registered ``template-conv`` factory: ``hidden_size`` (64), ``vocab_size``, ``max_words``."""
    return TinyConvBackbone(**dict(config or {}))
