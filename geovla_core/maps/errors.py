"""Map errors and warnings. ``MapError`` itself lives in :mod:`geovla_core.errors`; it is re-exported
here so map code imports everything map-related from one place."""

from __future__ import annotations

import warnings

from geovla_core.errors import GeovlaWarning, MapError

__all__ = ["MapError", "MapWarning", "warn_repaired", "where"]


class MapWarning(GeovlaWarning):
    """A map was loaded but something was repaired or dropped; the message names the file and id."""


def where(source_path: str | None, element: str | None = None) -> str:
    """``"file.xml, lanelet 12"`` style location prefix for messages."""
    parts = [str(source_path) if source_path else "<in-memory map>"]
    if element:
        parts.append(element)
    return ", ".join(parts)


def warn_repaired(source_path: str | None, element: str, what: str) -> None:
    """Emit a :class:`MapWarning` naming the file and the element whose geometry was repaired."""
    warnings.warn(f"{where(source_path, element)}: {what}", MapWarning, stacklevel=3)
