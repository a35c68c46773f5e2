"""A saved geovla planner folder -> the planner, through the planner registry (no navsim needed)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from geovla_core import ConfigError, get_registry

PLANNER_FILE = "geovla_planner.json"  # geovla_core.saving.PLANNER_FILE (not imported: that module needs torch)


def saved_planner_name(directory: str | Path) -> str:
    """The registered planner name recorded in a saved planner folder."""
    marker = Path(directory) / PLANNER_FILE
    if not marker.is_file():
        raise ConfigError(f"{directory}: not a saved geovla planner (no {PLANNER_FILE}; save one with "
                          f"planner.save_pretrained(...) or geovla finetune)")
    try:
        name = json.loads(marker.read_text(encoding="utf-8")).get("planner")
    except (json.JSONDecodeError, AttributeError) as exc:
        raise ConfigError(f"{marker}: not a JSON object ({exc})") from None
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{marker}: field 'planner' (the registered planner name) is missing")
    return name


def load_saved_planner(directory: str | Path, name: str | None = None, device: str = "cpu") -> Any:
    """Any registered planner from its saved folder (``name`` overrides the recorded one), in eval mode."""
    name = name or saved_planner_name(directory)
    planner = get_registry("planner").get(name)({"pretrained": str(directory)})
    if hasattr(planner, "to"):
        planner = planner.to(device)
    if hasattr(planner, "eval"):
        planner.eval()
    return planner
