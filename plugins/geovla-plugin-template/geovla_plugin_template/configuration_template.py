"""The decoder's config: its sizes, saved as JSON next to the weights (to_dict/from_dict/presets: the core's base)."""

from dataclasses import dataclass

from geovla_core import ConfigError, DecoderConfig


@dataclass
class TemplateConfig(DecoderConfig):
    name = "template"
    presets = {"wide": {"width": 1024}}  # ``preset: wide`` in the factory config
    num_poses: int = 8
    interval_s: float = 0.5
    history_len: int = 4
    width: int = 256

    def validate(self) -> None:
        if self.width <= 0:
            raise ConfigError(f"template config field 'width' must be positive, got {self.width!r}")
