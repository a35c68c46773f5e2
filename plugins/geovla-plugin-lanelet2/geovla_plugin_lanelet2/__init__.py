"""Lanelet2 OSM map source for geovla (through the ``lanelet2`` library).

``Lanelet2Source().load(path)`` returns a :class:`geovla_core.maps.RoadMap`; the plugin registers it as
map source ``"lanelet2"`` through the ``geovla_register_map_sources`` hook (module
:mod:`geovla_plugin_lanelet2.plugin`, entry point ``geovla.lanelet2``).
"""

from geovla_plugin_lanelet2.plugin import Lanelet2Source

__all__ = ["Lanelet2Source"]
