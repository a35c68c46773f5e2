"""Hugging Face vision-language backbones for geovla (LLaVA-style, Qwen2-VL / Qwen2.5-VL, InternVL).

    from geovla_adapter_hf import build_tiny_backbone, load_backbone
    phi = build_tiny_backbone("llava", "/tmp/tiny", corpus=answers, seed=0)
    phi = load_backbone("/tmp/tiny")          # family read from geovla_backbone.json
"""

from __future__ import annotations

from pathlib import Path

from geovla_core import ValidationError

from .base import META_FILE, HFBackbone, read_meta
from .families import FAMILIES, InternVLBackbone, LlavaBackbone, Qwen25VLBackbone, Qwen2VLBackbone
from .tiny import build_tiny_backbone
from .tokenizer import train_tokenizer

__all__ = ["FAMILIES", "HFBackbone", "InternVLBackbone", "LlavaBackbone", "META_FILE", "Qwen25VLBackbone",
           "Qwen2VLBackbone", "build_tiny_backbone", "load_backbone", "train_tokenizer"]


def load_backbone(directory: str | Path, **options) -> HFBackbone:
    """Load a backbone saved with ``save_pretrained``, picking the family from ``geovla_backbone.json``."""
    meta = read_meta(Path(directory))
    if meta is None:
        raise ValidationError(f"{directory}: no {META_FILE}; load it with the family's class instead")
    if meta["family"] not in FAMILIES:
        raise ValidationError(f"{Path(directory) / META_FILE}: unknown family '{meta['family']}'; "
                              f"known: {', '.join(FAMILIES)}")
    return FAMILIES[meta["family"]].from_pretrained(directory, **options)
