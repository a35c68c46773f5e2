"""Resolving a planner config's ``backbone`` entry to a backbone object.

A ready object, a registered backbone family name (with an optional local weights path), or a directory
a backbone saved itself into (its ``geovla_backbone.json`` names the family). Families are found through
``get_registry("backbone")``; this module knows no backbone itself and imports no torch.

It also declares the backbone contract's optional capability :class:`LanguageModelBackbone` (the backbone's
LLM continues the prompt's sequence, for decoders that decode with the VLM itself) and
:func:`require_lm_decoding`, the one-line error for a backbone without it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

from .errors import ConfigError
from .plugins import get_registry

if TYPE_CHECKING:
    import torch

__all__ = ["BACKBONE_FILE", "LanguageModelBackbone", "read_backbone_family", "require_lm_decoding",
           "resolve_backbone"]

_LM_METHODS = ("lm_input_embeddings", "lm_output_embeddings", "lm_forward")


@runtime_checkable
class LanguageModelBackbone(Protocol):
    """Optional capability of a :class:`~geovla_core.Backbone`: its LLM can continue the prompt's sequence.

    A backbone offering it fills ``BackboneOutput.lm_inputs`` in :meth:`encode` (the prompt's LLM input
    sequence: token embeddings with the image features merged, ``(B, K, d_h)``, under the same
    ``attention_mask`` as F) and gives the LLM's pieces below. A decoder that writes its tokens into the
    backbone's vocabulary runs them without owning them (they stay the frozen backbone's weights).
    """

    lm_vocab_size: int  # rows of the LLM's vocabulary (input embeddings and LM head)

    def lm_input_embeddings(self) -> "torch.nn.Module":
        """The LLM's input embedding table (``(lm_vocab_size, d_h)`` weight)."""
        ...

    def lm_output_embeddings(self) -> "torch.nn.Module":
        """The LLM's head: hidden states after the final norm -> ``lm_vocab_size`` logits."""
        ...

    def lm_forward(self, inputs_embeds: "torch.Tensor", attention_mask: "torch.Tensor", position_ids: "torch.Tensor",
                   past_key_values: Any = None, use_cache: bool = False) -> tuple["torch.Tensor", Any]:
        """The LLM's layers on ``inputs_embeds`` ``(B, L, d_h)`` at RoPE ``position_ids`` ``(B, L)``;
        ``attention_mask`` ``(B, past + L)`` covers the cached and the new positions. Returns the last layer's
        hidden states after the final norm ``(B, L, d_h)`` and the key/value cache (``None`` without
        ``use_cache``; a cache passed in is extended in place and returned)."""
        ...


def require_lm_decoding(backbone: Any, option: str, who: str) -> Any:
    """``backbone`` if it offers :class:`LanguageModelBackbone`, else a one-line :class:`ConfigError`
    naming the backbone, the option and the planner ``who``."""
    missing = [m for m in _LM_METHODS if not callable(getattr(backbone, m, None))]
    supported = getattr(backbone, "lm_decoding", True)
    if missing or not supported or not hasattr(backbone, "lm_vocab_size"):
        name = getattr(backbone, "family", None) or type(backbone).__name__
        why = f"it lacks {', '.join(missing)}" if missing else getattr(backbone, "lm_decoding_reason", None) or \
            "it does not offer the LLM-decoding capability (geovla_core.backbones.LanguageModelBackbone)"
        raise ConfigError(f"{who}: option '{option}' needs a backbone whose LLM decodes; backbone '{name}' "
                          f"cannot ({why})")
    return backbone

BACKBONE_FILE = "geovla_backbone.json"


def resolve_backbone(spec: Any, path: str | os.PathLike | None = None,
                     options: Mapping[str, Any] | None = None) -> Any:
    """A ready backbone object, a registered family name (with an optional local ``path``), or a saved dir."""
    if spec is None:
        raise ConfigError("planner config needs 'backbone': a backbone object, a registered backbone family name "
                          "(with 'backbone_path' for local weights), or a directory saved by a backbone")
    if not isinstance(spec, (str, os.PathLike)):
        missing = [m for m in ("encode", "parameters") if not callable(getattr(spec, m, None))]
        if missing or not hasattr(spec, "hidden_size"):
            raise ConfigError(f"'backbone' object {type(spec).__name__} is not a geovla Backbone "
                              f"(needs hidden_size, encode(), parameters())")
        return spec
    family, where = str(spec), path
    marker = Path(str(spec)) / BACKBONE_FILE
    if marker.is_file():
        family, where = read_backbone_family(marker), str(spec)
    cfg = dict(options or {})
    if where is not None:
        if not Path(where).exists():
            raise ConfigError(f"backbone path {where} does not exist")
        cfg["pretrained"] = str(where)
    return get_registry("backbone").get(family)(cfg)


def read_backbone_family(marker: Path) -> str:
    """The registered family named by a backbone's ``geovla_backbone.json``."""
    try:
        info = json.loads(marker.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{marker}: cannot read the backbone marker ({exc})") from None
    family = info.get("family") or info.get("name") if isinstance(info, dict) else None
    if not isinstance(family, str):
        raise ConfigError(f"{marker}: field 'family' (the registered backbone name) is missing")
    return family
