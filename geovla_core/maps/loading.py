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
    _check_readable(p)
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
    raise MapError(f"{p}: unsupported map format{_content_hint(p)}; known map sources: {known}")


def _check_readable(p: Path) -> None:
    """What is wrong with a path that cannot be a map file, in words (not "unsupported format")."""
    if p.is_dir():
        raise MapError(f"{p}: is a directory, not a map file")
    if not p.exists():
        raise MapError(f"{p}: no such map file")
    try:
        with open(p, "rb") as fh:
            head = fh.read(SNIFF_BYTES)
    except PermissionError:
        raise MapError(f"{p}: cannot read the map file (permission denied)") from None
    except OSError as exc:
        raise MapError(f"{p}: cannot read the map file ({exc.strerror or exc})") from None
    if not head:
        raise MapError(f"{p}: the map file is empty")
    encoding = _utf16(head)
    if encoding:
        raise MapError(f"{p}: the map file is {encoding} text; geovla reads map files in UTF-8 "
                       f"(convert it, e.g. iconv -f {encoding} -t UTF-8 {p.name} > {p.stem}-utf8{p.suffix})")


def _utf16(head: bytes) -> str | None:
    if head.startswith((b"\xff\xfe", b"\xfe\xff")):
        return "UTF-16"
    if len(head) >= 4 and head[1:2] == b"\x00" and head[3:4] == b"\x00" and head[0:1] != b"\x00":
        return "UTF-16LE"  # no byte-order mark, ASCII characters as little-endian code units
    if len(head) >= 4 and head[0:1] == b"\x00" and head[2:3] == b"\x00" and head[1:2] != b"\x00":
        return "UTF-16BE"
    return None


def _content_hint(p: Path) -> str:
    """A short description of what the file looks like, for the unsupported-format message."""
    with open(p, "rb") as fh:
        head = fh.read(SNIFF_BYTES)
    text = head.lstrip(b"\xef\xbb\xbf").lstrip()
    if b"\x00" in head:
        return " (a binary file)"
    if text.startswith(b"<"):
        return " (XML, but no reader knows its root element)"
    return " (not XML)"


def load_map(path: str | Path, source: str | None = None) -> RoadMap:
    """Load a road map with the registered source that accepts ``path`` (see :func:`find_map_source`).

    A map without any lane is a :class:`MapError`, whatever its format (every command needs lanes)."""
    _, src = find_map_source(path, source)
    rmap = src.load(Path(path))
    if not isinstance(rmap, RoadMap):
        raise MapError(f"{path}: map source {getattr(src, 'name', src)!r} returned {type(rmap).__name__}, not RoadMap")
    if not rmap.lanes:  # one rule for every reader: a map file without lanes is an error
        raise MapError(f"{path}: the map has no lanes (nothing drivable or walkable was read); every geovla command needs lanes")
    return rmap


def load_tracks(path: str | Path, source: str | None = None) -> list[LoggedTrack]:
    """Logged traffic stored in a map file; ``[]`` when its source has no ``load_tracks``."""
    _, src = find_map_source(path, source)
    fn = getattr(src, "load_tracks", None)
    return list(fn(Path(path))) if fn is not None else []
