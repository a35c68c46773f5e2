"""ASAM OpenDRIVE (.xodr) map source for geovla.

``OpenDriveSource().load(path)`` returns a :class:`geovla_core.maps.RoadMap`; the plugin registers it as
map source ``"opendrive"`` through the ``geovla_register_map_sources`` hook (module
:mod:`geovla_plugin_opendrive.plugin`, entry point ``geovla.opendrive``).
"""

from geovla_plugin_opendrive.build import lane_key, read_opendrive
from geovla_plugin_opendrive.plugin import OpenDriveSource

__all__ = ["OpenDriveSource", "lane_key", "read_opendrive"]
