"""The planner base class and the decoder-config base: a planner plugin declares, the core saves and loads.

As LeRobot's ``PreTrainedPolicy`` and PEFT's (name, config class, model class), a planner plugin writes::

    @dataclass
    class MyConfig(DecoderConfig):
        name = "mine"                               # used in error messages
        presets = {"original": {"width": 1024}}     # optional named sizes ("preset: original")
        width: int = 64

    class MyPlanner(PretrainedPlanner):
        name = "mine"                               # the registered name, written to geovla_planner.json
        config_class = MyConfig
        decoder_class = MyDecoder                   # MyDecoder(config, feature_dim) -> ActionDecoder

and registers ``MyPlanner.from_config`` as the factory (lazily: ``lazy_factory("pkg.planner:MyPlanner.from_config")``).
``save_pretrained`` / ``from_pretrained`` (safetensors weights + JSON config, :mod:`geovla_core.saving`), the
factory's config keys (``pretrained``, ``backbone``, ``backbone_path``, ``backbone_config``, ``preset``,
``prompt_builder``, every other key a config field) and their errors are written here once.

Nothing has to inherit from this: :func:`geovla_core.apply` and the recipe take any object satisfying the
duck-typed :class:`~geovla_core.Planner` contract.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import torch

from .backbones import resolve_backbone
from .errors import ConfigError
from .planner import VLAPlanner
from .saving import PLANNER_FILE, WEIGHTS_FILE, load_decoder_state, read_planner, save_planner, saved_planner_backbone

__all__ = ["DecoderConfig", "PretrainedPlanner", "RESERVED_KEYS"]

#: factory config keys that are not decoder-config fields
RESERVED_KEYS = ("pretrained", "backbone", "backbone_path", "backbone_config", "prompt_builder", "preset")


def _plain(value: Any) -> Any:
    """Tuples as lists and numpy scalars as Python numbers (inside lists and dicts too), so ``to_dict`` is exactly what JSON holds."""
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if not isinstance(value, (bool, int, float, str)) and callable(getattr(value, "item", None)):
        return value.item()  # a numpy scalar
    return value


class DecoderConfig:
    """Base of a decoder's config ``@dataclass``: ``to_dict``, ``from_dict``, named presets, validation.

    Subclasses set ``name`` (for messages), may set ``presets`` (preset name -> field values; ``"tiny"``,
    the dataclass defaults, is always there) and override :meth:`validate` (raise :class:`ConfigError`).
    """

    name: ClassVar[str] = "decoder"
    presets: ClassVar[dict[str, dict[str, Any]]] = {}

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise :class:`~geovla_core.ConfigError` naming the field when a value is invalid."""

    def to_dict(self) -> dict[str, Any]:
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}  # type: ignore[arg-type]

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None = None, where: str | None = None) -> Any:
        """A validated config from field values; unknown fields and bad values raise :class:`ConfigError` naming ``where``."""
        where = where or f"{cls.name} config"
        data = dict(data or {})
        known = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"{where}: unknown field(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        try:
            return cls(**data)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: {exc}") from None

    @classmethod
    def preset_names(cls) -> list[str]:
        return ["tiny", *sorted(set(cls.presets) - {"tiny"})]

    @classmethod
    def from_preset(cls, preset: str | None = None, overrides: Mapping[str, Any] | None = None,
                    where: str | None = None) -> Any:
        """The named preset's values (``None`` or ``"tiny"``: the dataclass defaults) with ``overrides`` on top."""
        if preset is None or preset == "tiny":
            base: Mapping[str, Any] = cls.presets.get("tiny", {})
        elif preset in cls.presets:
            base = cls.presets[preset]
        else:
            names = " or ".join(repr(n) for n in cls.preset_names())
            raise ConfigError(f"{cls.name} config field 'preset' must be {names}, got {preset!r}")
        return cls.from_dict({**base, **dict(overrides or {})}, where)


class PretrainedPlanner(VLAPlanner):
    """A :class:`~geovla_core.VLAPlanner` whose subclass declares ``name``, ``config_class`` and ``decoder_class``.

    Optional declarations: ``default_backbone`` (factory config keys used when the config names no backbone,
    e.g. ``{"backbone": "llava", "backbone_config": {"tiny": {"seed": 0}}}``); :meth:`build_decoder` and
    :meth:`extra_files` when the decoder owns more than its weights (a tokenizer file, say).
    """

    name: ClassVar[str]
    config_class: ClassVar[type[DecoderConfig]]
    decoder_class: ClassVar[type[torch.nn.Module]]
    default_backbone: ClassVar[Mapping[str, Any] | None] = None

    # ------------------------------------------------------------------ the registered factory
    @classmethod
    def from_config(cls, config: Mapping[str, Any] | None = None) -> PretrainedPlanner:
        """The planner factory: ``pretrained`` (a saved planner directory, optionally with an overriding
        ``backbone``), or a backbone (``backbone`` = object, registered family name or saved backbone
        directory, with ``backbone_path`` / ``backbone_config``; ``default_backbone`` when absent), an
        optional ``preset`` and decoder-config fields."""
        config = dict(config or {})
        if config.get("pretrained"):
            return cls.from_pretrained(config["pretrained"], backbone=config.get("backbone"))
        if config.get("backbone") is None and cls.default_backbone:
            config = {**dict(cls.default_backbone), **{k: v for k, v in config.items() if v is not None}}
        backbone = resolve_backbone(config.get("backbone"), config.get("backbone_path"), config.get("backbone_config"))
        fields = {k: v for k, v in config.items() if k not in RESERVED_KEYS}
        decoder_config = cls.config_class.from_preset(config.get("preset"), fields, where=f"{cls.name} planner config")
        return cls(backbone, cls.build_decoder(decoder_config, int(backbone.hidden_size)), config.get("prompt_builder"))

    @classmethod
    def build_decoder(cls, config: DecoderConfig, feature_dim: int, directory: Path | None = None) -> torch.nn.Module:
        """``decoder_class(config, feature_dim)``; ``directory`` is the saved planner's when loading one."""
        return cls.decoder_class(config, feature_dim)  # type: ignore[call-arg]

    def extra_files(self) -> dict[str, bytes]:
        """Files saved next to the weights (name -> bytes); read them back in :meth:`build_decoder`."""
        return {}

    # ------------------------------------------------------------------ save / load
    def save_pretrained(self, directory: str | os.PathLike, save_backbone: bool = True) -> Path:
        """Decoder weights (safetensors), its config (JSON), :meth:`extra_files`, and the backbone if it can save."""
        config = getattr(self.decoder, "config", None)
        if not isinstance(config, DecoderConfig):
            raise ConfigError(f"{type(self).__name__}.decoder has no DecoderConfig 'config' to save")
        return save_planner(directory, self.name, config.to_dict(), self.decoder, self.backbone, save_backbone,
                            self.extra_files())

    @classmethod
    def from_pretrained(cls, directory: str | os.PathLike, backbone: Any = None) -> PretrainedPlanner:
        """Load a saved planner; ``backbone`` overrides (or supplies, if none was saved) the backbone."""
        root = Path(directory)
        info, state, backbone_dir = read_planner(root, cls.name)
        config = cls.config_class.from_dict(info["decoder"], where=f"{root / PLANNER_FILE} field 'decoder'")
        backbone = saved_planner_backbone(root, info, backbone_dir, backbone)
        decoder = cls.build_decoder(config, int(backbone.hidden_size), root)
        load_decoder_state(decoder, state, str(root / WEIGHTS_FILE))
        return cls(backbone, decoder)
