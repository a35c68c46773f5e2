"""The ReCogDrive planner: a backbone, the NAVSIM prompt and the diffusion decoder, with save/load."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from geovla_core import ConfigError, VLAPlanner, hub

from .configuration_recogdrive import ReCogDriveConfig
from .modeling_recogdrive import ReCogDriveDecoder

NAME = "recogdrive"
_RESERVED = ("pretrained", "backbone", "backbone_path", "backbone_config", "prompt_builder", "preset")


class ReCogDrivePlanner(VLAPlanner):
    """``VLAPlanner`` with a :class:`ReCogDriveDecoder`; ``plan(PlanningInput) -> Trajectory`` unchanged."""

    decoder: ReCogDriveDecoder

    def save_pretrained(self, directory: str | os.PathLike, save_backbone: bool = True) -> Path:
        """Decoder weights (safetensors) and config (JSON), and the backbone if it can save itself."""
        return hub.save_planner(directory, NAME, self.decoder.config.to_dict(), self.decoder, self.backbone,
                                save_backbone)

    @classmethod
    def from_pretrained(cls, directory: str | os.PathLike, backbone: Any = None) -> ReCogDrivePlanner:
        """Load a saved planner; ``backbone`` overrides (or supplies, if none was saved) the backbone."""
        info, state, backbone_dir = hub.read_planner(directory, NAME)
        config = ReCogDriveConfig.from_dict(info["decoder"], where=f"{Path(directory) / hub.PLANNER_FILE} field 'decoder'")
        backbone = hub.saved_planner_backbone(directory, info, backbone_dir, backbone)
        decoder = ReCogDriveDecoder(config, backbone.hidden_size)
        hub.load_decoder_state(decoder, state, str(Path(directory) / hub.WEIGHTS_FILE))
        return cls(backbone, decoder)


def build_planner(config: Mapping[str, Any] | None = None) -> ReCogDrivePlanner:
    """The registered factory.

    ``config``: ``pretrained`` (a saved planner dir) or ``backbone`` (object, registered family name, or saved
    backbone dir) with optional ``backbone_path`` / ``backbone_config``; ``preset: original`` for the
    published sizes; every other key is a :class:`ReCogDriveConfig` field (``d_model``, ``num_layers``, ...).
    """
    config = dict(config or {})
    if config.get("pretrained"):
        return ReCogDrivePlanner.from_pretrained(config["pretrained"], backbone=config.get("backbone"))
    backbone = hub.resolve_backbone(config.get("backbone"), config.get("backbone_path"), config.get("backbone_config"))
    fields = {k: v for k, v in config.items() if k not in _RESERVED}
    preset = config.get("preset")
    if preset not in (None, "tiny", "original"):
        raise ConfigError(f"recogdrive config field 'preset' must be 'tiny' or 'original', got {preset!r}")
    decoder_config = ReCogDriveConfig.original(**fields) if preset == "original" else ReCogDriveConfig.from_dict(fields)
    return ReCogDrivePlanner(backbone, ReCogDriveDecoder(decoder_config, backbone.hidden_size),
                             config.get("prompt_builder"))
