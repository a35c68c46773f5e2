"""The sample maps shipped as package data (``geovla_core/data/maps``, see its PROVENANCE.md), and those
that installed map-source plugins ship (a source's optional ``sample_maps()``)."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from geovla_core.maps.errors import MapError

__all__ = ["SAMPLE_SUFFIXES", "installed_sample_maps", "sample_map", "sample_maps"]

SAMPLE_SUFFIXES = (".xml", ".osm", ".xodr")


def _root() -> Path:
    return Path(str(files("geovla_core") / "data" / "maps"))


def sample_maps(fmt: str | None = None) -> list[Path]:
    """Paths of the sample maps bundled with geovla-core, optionally of one folder (``commonroad``, ``opendrive``)."""
    root = _root()
    folders = [root / fmt] if fmt else sorted(p for p in root.iterdir() if p.is_dir())
    return sorted(p for d in folders if d.is_dir() for p in d.iterdir() if p.suffix in SAMPLE_SUFFIXES)


def installed_sample_maps() -> list[Path]:
    """The core's sample maps plus every registered map source's ``sample_maps()``, ordered by (format,
    file name) wherever each lives, so the order does not depend on where a package is installed."""
    from geovla_core.plugins import get_registry

    keyed = {(p.parent.name, p.name): p for p in sample_maps()}  # the core's folders are named by format
    for entry in get_registry("map_source"):
        offered = getattr(entry.obj, "sample_maps", None)
        if callable(offered):
            keyed.update({(entry.name, Path(p).name): Path(p) for p in offered()})
    return [keyed[k] for k in sorted(keyed)]


def sample_map(name: str) -> Path:
    """Path of a bundled (or plugin-shipped) sample map by file name (``"USA_US101-4_1_T-1.xml"``) or stem."""
    for p in sample_maps():
        if name in (p.name, p.stem):
            return p
    for p in installed_sample_maps():
        if name in (p.name, p.stem):
            return p
    known = ", ".join(p.name for p in installed_sample_maps())
    raise MapError(f"no bundled sample map {name!r}; bundled: {known}")
