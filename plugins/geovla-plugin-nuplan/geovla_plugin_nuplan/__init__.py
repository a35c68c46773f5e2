"""nuPlan maps and OpenScene/NAVSIM logs for geovla.

Public API (what other plugins may build on)::

    from geovla_plugin_nuplan import load_nuplan_map, read_nuplan_layers, find_map_file, read_geopackage

* :func:`load_nuplan_map(path) <geovla_plugin_nuplan.roadmap.load_nuplan_map>` -> ``RoadMap``
* :func:`read_nuplan_layers(path) <geovla_plugin_nuplan.nuplan_map.read_nuplan_layers>` -> ``NuPlanLayers``
  (every nuPlan layer as arrays, in the map's projected CRS)
* :func:`find_map_file(maps_root, location) <geovla_plugin_nuplan.nuplan_map.find_map_file>`
* :func:`read_geopackage(path) <geovla_plugin_nuplan.gpkg.read_geopackage>` (any GeoPackage, stored CRS)
"""

from .gpkg import GeoPackage, Layer, read_geopackage
from .nuplan_map import NuPlanLayers, find_map_file, map_locations, read_nuplan_layers
from .roadmap import build_road_map, load_nuplan_map

__all__ = ["GeoPackage", "Layer", "NuPlanLayers", "build_road_map", "find_map_file", "load_nuplan_map",
           "map_locations", "read_geopackage", "read_nuplan_layers"]
