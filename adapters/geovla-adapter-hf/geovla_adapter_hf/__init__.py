"""Hugging Face vision-language backbones for geovla (LLaVA-style, Qwen2-VL / Qwen2.5-VL, InternVL).

    from geovla_adapter_hf import build_tiny_backbone, load_backbone
    phi = build_tiny_backbone("llava", "/tmp/tiny", corpus=answers, seed=0)
    phi = load_backbone("/tmp/tiny")          # family read from geovla_backbone.json

``transformers`` is imported on first use of a name below, not when geovla discovers the plugin, so
``geovla plugins`` and every other command start without paying for it.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from geovla_core import ValidationError

_LAZY = {
    "FAMILIES": "families", "InternVLBackbone": "families", "LlavaBackbone": "families",
    "Qwen25VLBackbone": "families", "Qwen2VLBackbone": "families", "HFBackbone": "base", "META_FILE": "base",
    "build_tiny_backbone": "tiny", "train_tokenizer": "tokenizer",
}

__all__ = [*sorted(_LAZY), "load_backbone"]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def load_backbone(directory: str | Path, **options: Any) -> Any:
    """Load a backbone saved with ``save_pretrained``, picking the family from ``geovla_backbone.json``."""
    from .base import META_FILE, read_meta
    from .families import FAMILIES

    meta = read_meta(Path(directory))
    if meta is None:
        raise ValidationError(f"{directory}: no {META_FILE}; load it with the family's class instead")
    if meta["family"] not in FAMILIES:
        raise ValidationError(f"{Path(directory) / META_FILE}: unknown family '{meta['family']}'; "
                              f"known: {', '.join(FAMILIES)}")
    return FAMILIES[meta["family"]].from_pretrained(directory, **options)
