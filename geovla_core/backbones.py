"""Resolving a planner config's ``backbone`` entry to a backbone object.

A ready object, a registered backbone family name (with an optional local weights path), or a directory
a backbone saved itself into (its ``geovla_backbone.json`` names the family). Families are found through
``get_registry("backbone")``; this module knows no backbone itself and imports no torch.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .plugins import get_registry

__all__ = ["BACKBONE_FILE", "read_backbone_family", "resolve_backbone"]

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
