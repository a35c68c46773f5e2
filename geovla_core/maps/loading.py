"""Choosing the registered map source for a file: ``load_map(path)`` and ``load_tracks(path)``; and
:func:`head_contains`, the file sniffing a map source's ``can_load`` usually needs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from geovla_core.maps.errors import MapError
from geovla_core.maps.roadmap import RoadMap
from geovla_core.maps.tracks import LoggedTrack

__all__ = ["find_map_source", "head_contains", "load_map", "load_tracks"]

SNIFF_BYTES = 4096


def head_contains(path: str | Path, marker: bytes, nbytes: int = SNIFF_BYTES) -> bool:
    """True when the first ``nbytes`` of the file contain ``marker`` (e.g. ``b"<OpenDRIVE"``).

    For a map source's ``can_load``: an unreadable file (missing, a directory, no permission) is
    False, not an error, so the next source can be asked.
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(nbytes)
    except OSError:
        return False
    return marker in head


def _sources() -> list[tuple[str, Any]]:
    from geovla_core.plugins import get_registry

    return [(e.name, e.obj) for e in get_registry("map_source")]


def find_map_source(path: str | Path, source: str | None = None) -> tuple[str, Any]:
    """``(name, source)`` of the map source that reads ``path``.

    With ``source`` given, that registered source is used. Otherwise the sources whose ``suffixes``
    match the file name are asked ``can_load(path)`` first, then all others. Raises :class:`MapError`
    listing the known sources when none accepts the file.
    """
    p = Path(path)
    if not p.is_file():
        raise MapError(f"{p}: no such map file")
    if source is not None:
        from geovla_core.plugins import get_registry

        return source, get_registry("map_source").get(source)
    sources = _sources()
    name_l = p.name.lower()
    by_suffix = [(n, s) for n, s in sources if any(name_l.endswith(x.lower()) for x in getattr(s, "suffixes", ()))]
    rest = [(n, s) for n, s in sources if (n, s) not in by_suffix]
    for n, s in by_suffix + rest:
        try:
            if s.can_load(p):
                return n, s
        except MapError:
            raise
        except Exception:  # noqa: BLE001, S112 - a source that cannot even sniff the file does not take it
            continue
    known = ", ".join(f"{n} ({'/'.join(getattr(s, 'suffixes', ()))})" for n, s in sources) or "none installed"
    raise MapError(f"{p}: unsupported map format; known map sources: {known}")


def load_map(path: str | Path, source: str | None = None) -> RoadMap:
    """Load a road map with the registered source that accepts ``path`` (see :func:`find_map_source`)."""
    _, src = find_map_source(path, source)
    rmap = src.load(Path(path))
    if not isinstance(rmap, RoadMap):
        raise MapError(f"{path}: map source {getattr(src, 'name', src)!r} returned {type(rmap).__name__}, not RoadMap")
    return rmap


def load_tracks(path: str | Path, source: str | None = None) -> list[LoggedTrack]:
    """Logged traffic stored in a map file; ``[]`` when its source has no ``load_tracks``."""
    _, src = find_map_source(path, source)
    fn = getattr(src, "load_tracks", None)
    return list(fn(Path(path))) if fn is not None else []
