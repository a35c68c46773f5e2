"""A planner's local on-disk format (safetensors weights + JSON config): writing and reading it.

Written once for every planner: :class:`geovla_core.PretrainedPlanner` calls these in its
``save_pretrained`` / ``from_pretrained``; a planner that inherits nothing may call them itself. A
planner directory::

    geovla_planner.json     {"planner": NAME, "format_version": 1, "decoder": {...}, "feature_dim": d_h,
                             "backbone": "backbone" | null}
    decoder.safetensors     the decoder's state dict
    backbone/               the backbone's own save_pretrained output (with geovla_backbone.json naming
                            its registered family), when the backbone can save itself

``save_pretrained`` is :func:`save_planner`; ``from_pretrained`` is :func:`read_planner`, the decoder
built from ``info["decoder"]``, the backbone from :func:`saved_planner_backbone` (resolved by family
name through :mod:`geovla_core.backbones`) and the weights loaded by :func:`load_decoder_state`.
Weights are read with safetensors only (no pickle).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from .backbones import BACKBONE_FILE, resolve_backbone
from .errors import ConfigError, ValidationError
from .version import __version__

__all__ = [
    "BACKBONE_FILE", "FORMAT_VERSION", "PLANNER_FILE", "WEIGHTS_FILE", "load_decoder_state", "read_planner",
    "save_planner", "saved_planner_backbone",
]

PLANNER_FILE = "geovla_planner.json"
WEIGHTS_FILE = "decoder.safetensors"
FORMAT_VERSION = 1


def save_planner(directory: str | os.PathLike, name: str, decoder_config: Mapping[str, Any],
                 decoder: torch.nn.Module, backbone: Any, save_backbone: bool = True,
                 extra_files: Mapping[str, bytes] | None = None) -> Path:
    """Write a planner directory (see the module docstring); ``extra_files`` are written next to the weights.

    ``geovla_planner.json`` is written last (atomically), so a directory holding it is complete.
    """
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in decoder.state_dict().items()}
    save_file(state, str(out / WEIGHTS_FILE))
    for fname, data in (extra_files or {}).items():
        (out / fname).write_bytes(data)
    backbone_dir = None
    if save_backbone and callable(getattr(backbone, "save_pretrained", None)):
        backbone.save_pretrained(str(out / "backbone"))
        backbone_dir = "backbone"
    info = {"planner": name, "format_version": FORMAT_VERSION, "geovla_core": __version__,
            "decoder": dict(decoder_config), "feature_dim": int(backbone.hidden_size), "backbone": backbone_dir}
    tmp = out / (PLANNER_FILE + ".tmp")
    tmp.write_text(json.dumps(info, indent=2))
    os.replace(tmp, out / PLANNER_FILE)
    return out


def read_planner(directory: str | os.PathLike, name: str) -> tuple[dict[str, Any], dict[str, torch.Tensor], Path | None]:
    """(planner json, decoder state dict, backbone dir or None) of a saved planner, validated."""
    root = Path(directory)
    marker = root / PLANNER_FILE
    if not marker.is_file():
        raise ConfigError(f"{root} is not a saved geovla planner (no {PLANNER_FILE})")
    try:
        info = json.loads(marker.read_text())
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{marker}: invalid JSON at line {exc.lineno}: {exc.msg}") from None
    if not isinstance(info, dict):
        raise ConfigError(f"{marker}: expected a JSON object, got {type(info).__name__}")
    if info.get("planner") != name:
        raise ConfigError(f"{marker}: field 'planner' is {info.get('planner')!r}, this loader reads {name!r}")
    if info.get("format_version") != FORMAT_VERSION:
        raise ConfigError(f"{marker}: unsupported format_version {info.get('format_version')!r} (expected {FORMAT_VERSION})")
    for key in ("decoder", "feature_dim"):
        if key not in info:
            raise ConfigError(f"{marker}: field '{key}' is missing")
    try:
        state = load_file(str(root / WEIGHTS_FILE))
    except Exception as exc:  # OSError, or safetensors' own error types for a corrupt file
        raise ConfigError(f"{root / WEIGHTS_FILE}: cannot read decoder weights ({exc})") from None
    backbone_dir = root / info["backbone"] if info.get("backbone") else None
    return info, state, backbone_dir


def saved_planner_backbone(directory: str | os.PathLike, info: Mapping[str, Any], backbone_dir: Path | None,
                           backbone: Any = None) -> Any:
    """The backbone of a saved planner: ``backbone`` (an override) or the one saved in ``backbone_dir``.

    Checks its hidden size against the decoder's ``feature_dim``.
    """
    if backbone is None:
        if backbone_dir is None:
            raise ConfigError(f"{directory}: the backbone was not saved with the planner; pass backbone=...")
        backbone = str(backbone_dir)
    backbone = resolve_backbone(backbone)
    if int(backbone.hidden_size) != int(info["feature_dim"]):
        raise ConfigError(f"{directory}: decoder expects backbone hidden size {info['feature_dim']}, "
                          f"the backbone has {backbone.hidden_size}")
    return backbone


def load_decoder_state(module: torch.nn.Module, state: Mapping[str, torch.Tensor], where: str) -> None:
    """Load ``state`` into ``module``; every key must match (a :class:`ValidationError` naming ``where`` if not)."""
    result = module.load_state_dict(dict(state), strict=False)
    if result.missing_keys or result.unexpected_keys:
        raise ValidationError(f"{where}: decoder weights do not match the config "
                              f"(missing {result.missing_keys[:5]}, unexpected {result.unexpected_keys[:5]})")
