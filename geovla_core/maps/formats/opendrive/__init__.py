"""ASAM OpenDRIVE (.xodr) map source, built into geovla-core (docs/map-formats/opendrive.md).

``OpenDriveSource().load(path)`` returns a :class:`geovla_core.maps.RoadMap`; the built-in plugin module
:mod:`geovla_core.maps.formats.opendrive.plugin` registers it as map source ``"opendrive"`` through the
``geovla_register_map_sources`` hook.
"""

from geovla_core.maps.formats.opendrive.build import lane_key, read_opendrive
from geovla_core.maps.formats.opendrive.plugin import OpenDriveSource

__all__ = ["OpenDriveSource", "lane_key", "read_opendrive"]
