"""The map-source object and its registration hook."""

from __future__ import annotations

from pathlib import Path

from geovla_core import hookimpl
from geovla_core.maps import RoadMap, head_contains

geovla_api = ">=1.0,<2"


class OpenDriveSource:
    """Reads ASAM OpenDRIVE 1.4-1.8 ``.xodr`` files (see :mod:`geovla_core.maps.formats.opendrive.build`).

    ``resolution`` is the sampling step (m) of lane centerlines and boundaries along the reference
    line; the geometry itself is evaluated exactly at each sample.
    """

    name = "opendrive"
    suffixes: tuple[str, ...] = (".xodr",)

    def __init__(self, resolution: float = 0.5) -> None:
        if not resolution > 0:
            raise ValueError(f"resolution must be positive, got {resolution}")
        self.resolution = float(resolution)

    def can_load(self, path: str | Path) -> bool:
        """True for files whose first kilobytes contain an ``<OpenDRIVE`` root tag."""
        return head_contains(path, b"<OpenDRIVE")

    def load(self, path: str | Path) -> RoadMap:
        from geovla_core.maps.formats.opendrive.build import read_opendrive

        return read_opendrive(Path(path), self.resolution)


@hookimpl
def geovla_register_map_sources(register) -> None:
    register("opendrive", OpenDriveSource(), description="ASAM OpenDRIVE .xodr (lanes, road marks, junctions)")
