"""The DynVLA planner: a backbone, the NAVSIM prompt and the FAST token decoder, with save/load."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from geovla_core import ConfigError, VLAPlanner, hub

from .configuration_dynvla import DynVLAConfig
from .modeling_dynvla import DynVLADecoder
from .processing_dynvla import FASTActionTokenizer

NAME = "dynvla"
TOKENIZER_FILE = "action_tokenizer.json"
_RESERVED = ("pretrained", "backbone", "backbone_path", "backbone_config", "prompt_builder", "preset")


class DynVLAPlanner(VLAPlanner):
    """``VLAPlanner`` with a :class:`DynVLADecoder`; ``plan(PlanningInput) -> Trajectory`` unchanged."""

    decoder: DynVLADecoder

    def save_pretrained(self, directory: str | os.PathLike, save_backbone: bool = True) -> Path:
        """Decoder weights (safetensors), config and action tokenizer (JSON), and the backbone if it can save."""
        tok = self.decoder.tokenizer.tokenizer.to_str().encode()
        return hub.save_planner(directory, NAME, self.decoder.config.to_dict(), self.decoder, self.backbone,
                                save_backbone, {TOKENIZER_FILE: tok})

    @classmethod
    def from_pretrained(cls, directory: str | os.PathLike, backbone: Any = None) -> DynVLAPlanner:
        """Load a saved planner; ``backbone`` overrides (or supplies, if none was saved) the backbone."""
        info, state, backbone_dir = hub.read_planner(directory, NAME)
        config = DynVLAConfig.from_dict(info["decoder"], where=f"{Path(directory) / hub.PLANNER_FILE} field 'decoder'")
        tok_file = Path(directory) / TOKENIZER_FILE
        if not tok_file.is_file():
            raise ConfigError(f"{tok_file}: the action tokenizer of the saved planner is missing")
        try:
            tokenizer = FASTActionTokenizer.load(tok_file, config)
        except Exception as exc:  # tokenizers raises plain Exceptions on malformed JSON
            raise ConfigError(f"{tok_file}: cannot read the action tokenizer ({exc})") from None
        backbone = hub.saved_planner_backbone(directory, info, backbone_dir, backbone)
        decoder = DynVLADecoder(config, backbone.hidden_size, tokenizer)
        hub.load_decoder_state(decoder, state, str(Path(directory) / hub.WEIGHTS_FILE))
        return cls(backbone, decoder)


def build_planner(config: Mapping[str, Any] | None = None) -> DynVLAPlanner:
    """The registered factory.

    ``config``: ``pretrained`` (a saved planner dir) or ``backbone`` (object, registered family name, or saved
    backbone dir) with optional ``backbone_path`` / ``backbone_config``; ``preset: original`` for the
    published sizes; every other key is a :class:`DynVLAConfig` field (``d_model``, ``num_layers``, ...).
    """
    config = dict(config or {})
    if config.get("pretrained"):
        return DynVLAPlanner.from_pretrained(config["pretrained"], backbone=config.get("backbone"))
    backbone = hub.resolve_backbone(config.get("backbone"), config.get("backbone_path"), config.get("backbone_config"))
    fields = {k: v for k, v in config.items() if k not in _RESERVED}
    preset = config.get("preset")
    if preset not in (None, "tiny", "original"):
        raise ConfigError(f"dynvla config field 'preset' must be 'tiny' or 'original', got {preset!r}")
    decoder_config = DynVLAConfig.original(**fields) if preset == "original" else DynVLAConfig.from_dict(fields)
    decoder = DynVLADecoder(decoder_config, backbone.hidden_size)
    return DynVLAPlanner(backbone, decoder, config.get("prompt_builder"))
