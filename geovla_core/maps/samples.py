"""The sample maps shipped as package data (``geovla_core/data/maps``, see its PROVENANCE.md)."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from geovla_core.maps.errors import MapError

__all__ = ["SAMPLE_SUFFIXES", "sample_map", "sample_maps"]

SAMPLE_SUFFIXES = (".xml", ".osm", ".xodr")


def _root() -> Path:
    return Path(str(files("geovla_core") / "data" / "maps"))


def sample_maps(fmt: str | None = None) -> list[Path]:
    """Paths of the bundled sample maps, optionally of one folder (``commonroad``, ``lanelet2``, ``opendrive``)."""
    root = _root()
    folders = [root / fmt] if fmt else sorted(p for p in root.iterdir() if p.is_dir())
    return sorted(p for d in folders if d.is_dir() for p in d.iterdir() if p.suffix in SAMPLE_SUFFIXES)


def sample_map(name: str) -> Path:
    """Path of a bundled sample map by file name (``"USA_US101-4_1_T-1.xml"``) or stem."""
    for p in sample_maps():
        if name in (p.name, p.stem):
            return p
    known = ", ".join(p.name for p in sample_maps())
    raise MapError(f"no bundled sample map {name!r}; bundled: {known}")
