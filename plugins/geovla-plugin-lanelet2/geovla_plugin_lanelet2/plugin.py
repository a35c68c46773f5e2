"""The Lanelet2 map-source object and its registration hook."""

from __future__ import annotations

import warnings
from pathlib import Path

from geovla_core import hookimpl
from geovla_core.errors import MapError
from geovla_core.maps import MapWarning, RoadMap, head_contains

geovla_api = ">=1.0,<2"


class Lanelet2Source:
    """Reads Lanelet2 OSM maps (lat/lon) through the ``lanelet2`` library.

    ``origin``: ``(lat, lon)`` of the local map frame's origin for the UTM projection; by default the
    file's first node, so coordinates are metres near 0. ``location``/``participant`` choose the
    Lanelet2 traffic rules (the wheel ships German rules; ``vehicle`` drives the lanes).
    """

    name = "lanelet2"
    suffixes: tuple[str, ...] = (".osm",)

    def __init__(self, origin: tuple[float, float] | None = None, location: str = "de", participant: str = "vehicle") -> None:
        self.origin = None if origin is None else (float(origin[0]), float(origin[1]))
        self.location = location
        self.participant = participant

    def sample_maps(self) -> list[Path]:
        """The sample map this plugin ships (package data, see ``data/PROVENANCE.md``)."""
        from importlib.resources import files

        return [Path(str(files("geovla_plugin_lanelet2") / "data" / "mapping_example.osm"))]

    def can_load(self, path: str | Path) -> bool:
        """True for OSM XML files whose first kilobytes contain ``<osm``."""
        return head_contains(path, b"<osm")

    def load(self, path: str | Path) -> RoadMap:
        path = Path(path)
        from geovla_plugin_lanelet2._osm import check_osm

        summary = check_osm(path)
        origin = self.origin or (summary.first_lat, summary.first_lon)
        return _load_checked(path, origin, self.location, self.participant, summary)


def _load_checked(path: Path, origin, location: str, participant: str, summary) -> RoadMap:
    import lanelet2
    from lanelet2 import routing, traffic_rules
    from lanelet2.io import Origin
    from lanelet2.projection import UtmProjector

    from geovla_core.maps.errors import where as _where
    from geovla_plugin_lanelet2.convert import (
        build_areas,
        build_boundaries,
        build_lanes,
        make_lanes,
    )
    from geovla_plugin_lanelet2.intersections import find_intersections

    def where(element: str) -> str:
        return _where(str(path), element)

    try:
        lmap, errors = lanelet2.io.loadRobust(str(path), UtmProjector(Origin(*origin)))
    except RuntimeError as exc:
        raise MapError(f"{path}: lanelet2 could not read the map: {exc}") from None
    for err in errors:
        warnings.warn(f"{path}: lanelet2: {err}", MapWarning, stacklevel=3)
    locations = {"de": traffic_rules.Locations.Germany, "germany": traffic_rules.Locations.Germany}
    participants = {"vehicle": traffic_rules.Participants.Vehicle, "bicycle": traffic_rules.Participants.Bicycle,
                    "pedestrian": traffic_rules.Participants.Pedestrian}  # fmt: skip
    if location.lower() not in locations or participant.lower() not in participants:
        raise MapError(f"{path}: unsupported traffic rules {location!r}/{participant!r}")
    rules = traffic_rules.create(locations[location.lower()], participants[participant.lower()])
    graph = routing.RoutingGraph(lmap, rules)
    try:
        records, crosswalk_lanelets = build_lanes(lmap, rules, graph, where)
        crosswalks, areas = build_areas(lmap, crosswalk_lanelets)
        boundaries = build_boundaries(lmap)
    except ValueError as exc:
        raise MapError(f"{path}: {exc}") from None
    intersections = find_intersections(records)
    lanes = make_lanes(records, where)
    meta = {
        "origin_lat": origin[0], "origin_lon": origin[1], "projection": "utm",
        "lanelets": len(lmap.laneletLayer), "areas": len(lmap.areaLayer),
        "regulatory_elements": len(lmap.regulatoryElementLayer), "lanelet2_errors": len(errors),
        "nodes": summary.nodes,
    }  # fmt: skip
    return RoadMap(path.stem, "lanelet2", str(path), lanes, intersections, crosswalks, boundaries, areas, meta)


@hookimpl
def geovla_register_map_sources(register) -> None:
    register("lanelet2", Lanelet2Source(), description="Lanelet2 OSM (lat/lon) via the lanelet2 library")
