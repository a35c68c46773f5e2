"""The part of nuplan-devkit's map API (``NuPlanMap``) that NAVSIM's PDM-Closed and metric caching use.

Over :class:`~geovla_plugin_nuplan.nuplan_map.NuPlanLayers`, with nuPlan's semantics and ORDER (answers come
in table-row order, which decides ties in NAVSIM's searches):

* lanes (``lanes_polygons``; baseline from ``baseline_paths.lane_fid``), lane connectors (``lane_connectors``;
  polygon from ``gen_lane_connectors_scaled_width_polygons``; a connector LEAVES ``exit_lane_fid`` and
  ENTERS ``entry_lane_fid``), roadblocks (``lane_groups_polygons``, interior lanes by ``lane_group_fid``),
  roadblock connectors (``lane_group_connectors``, interior connectors by ``lane_group_connector_fid``),
  intersections and car parks;
* ``proximal(point, radius, layer)``: objects whose geometry intersects the axis-aligned square of half side
  ``radius`` (``get_proximal_map_objects``); ``nearest(point, layer)``: ``get_distance_to_nearest_map_object``;
* baseline ``discrete_path``: the polyline's vertices with the heading to the next vertex, the last
  repeating the second last (``extract_discrete_polyline``).

Ids are strings, as nuPlan's map objects carry them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import shapely

from geovla_core.errors import MapError

from .nuplan_map import NuPlanLayers

ROADBLOCK, ROADBLOCK_CONNECTOR, LANE, LANE_CONNECTOR, INTERSECTION, CARPARK_AREA = (
    "ROADBLOCK", "ROADBLOCK_CONNECTOR", "LANE", "LANE_CONNECTOR", "INTERSECTION", "CARPARK_AREA")


def _id(value) -> str | None:
    """nuPlan compares id columns with ``astype(int)``: 12, 12.0 and "12" are the same id."""
    if value is None or (isinstance(value, float) and value != value):
        return None
    return str(int(float(value)))


def _speed(value) -> float | None:
    if value is None or (isinstance(value, float) and value != value):
        return None
    return float(value)


def discrete_path(line: shapely.LineString) -> np.ndarray:
    """``(n, 3)`` x, y, heading of a polyline's vertices (``compute_linestring_heading``)."""
    coords = np.asarray(shapely.get_coordinates(line), dtype=np.float64)
    vectors = np.diff(coords, axis=0)
    angles = np.arctan2(vectors.T[1], vectors.T[0])
    angles = np.append(angles, angles[-1])
    return np.column_stack([coords, angles])


@dataclass(eq=False)
class LaneEdge:
    """A lane or lane connector (nuPlan's ``LaneGraphEdgeMapObject``)."""

    id: str
    layer: str  # LANE or LANE_CONNECTOR
    roadblock_id: str
    polygon: shapely.Geometry
    baseline: shapely.LineString
    speed_limit_mps: float | None
    api: MapAPI = field(repr=False)

    @cached_property
    def discrete_path(self) -> np.ndarray:
        return discrete_path(self.baseline)

    @property
    def length(self) -> float:
        return float(self.baseline.length)

    @property
    def outgoing_edges(self) -> list[LaneEdge]:
        return self.api.outgoing_lanes(self)

    def get_roadblock_id(self) -> str:
        return self.roadblock_id


@dataclass(eq=False)
class Block:
    """A roadblock or roadblock connector (nuPlan's ``RoadBlockGraphEdgeMapObject``)."""

    id: str
    layer: str  # ROADBLOCK or ROADBLOCK_CONNECTOR
    polygon: shapely.Geometry
    api: MapAPI = field(repr=False)

    @property
    def interior_edges(self) -> list[LaneEdge]:
        return self.api.interior(self)

    @property
    def incoming_edges(self) -> list[Block]:
        return self.api.block_edges(self, incoming=True)

    @property
    def outgoing_edges(self) -> list[Block]:
        return self.api.block_edges(self, incoming=False)


@dataclass(eq=False)
class Area:
    id: str
    layer: str
    polygon: shapely.Geometry


class MapAPI:
    """nuPlan map queries over the layers of one map (see the module docstring)."""

    def __init__(self, layers: NuPlanLayers):
        self.layers = layers
        self.path = layers.path
        lanes = layers.layer("lanes_polygons")
        conns = layers.layer("lane_connectors")
        base = layers.layer("baseline_paths")
        conn_polys = layers.layer("gen_lane_connectors_scaled_width_polygons")
        lane_base: dict[str, shapely.LineString] = {}
        conn_base: dict[str, shapely.LineString] = {}
        for g, lf, cf in zip(base.geometry, base.column("lane_fid"), base.column("lane_connector_fid")):
            if _id(lf) is not None:
                lane_base.setdefault(_id(lf), g)
            elif _id(cf) is not None:
                conn_base.setdefault(_id(cf), g)
        conn_poly = {_id(c): g for c, g in zip(conn_polys.column("lane_connector_fid"), conn_polys.geometry)}

        def need(table: dict, key: str, what: str):
            if key not in table or table[key] is None:
                raise MapError(f"{self.path}: {what} {key} has no {'baseline path' if 'base' in what else 'polygon'}")
            return table[key]

        self.lanes: dict[str, LaneEdge] = {}
        for fid, g, rb, sp in zip(lanes.fids, lanes.geometry, lanes.column("lane_group_fid"), lanes.column("speed_limit_mps")):
            i = str(int(fid))
            self.lanes[i] = LaneEdge(i, LANE, _id(rb), g, need(lane_base, i, "lane (baseline)"), _speed(sp), self)
        self.connectors: dict[str, LaneEdge] = {}
        self._exit: dict[str, str] = {}
        self._entry: dict[str, str] = {}
        for fid, ex, en, rb, sp in zip(conns.fids, conns.column("exit_lane_fid"), conns.column("entry_lane_fid"),
                                       conns.column("lane_group_connector_fid"), conns.column("speed_limit_mps")):
            i = str(int(fid))
            self.connectors[i] = LaneEdge(i, LANE_CONNECTOR, _id(rb), need(conn_poly, i, "lane connector"),
                                          need(conn_base, i, "lane connector (baseline)"), _speed(sp), self)
            self._exit[i], self._entry[i] = _id(ex), _id(en)
        rbs = layers.layer("lane_groups_polygons")
        self.roadblocks = {str(int(f)): Block(str(int(f)), ROADBLOCK, g, self) for f, g in zip(rbs.fids, rbs.geometry)}
        rbc = layers.layer("lane_group_connectors")
        self.roadblock_connectors = {str(int(f)): Block(str(int(f)), ROADBLOCK_CONNECTOR, g, self)
                                     for f, g in zip(rbc.fids, rbc.geometry)}
        self._from = {str(int(f)): _id(a) for f, a in zip(rbc.fids, rbc.column("from_lane_group_fid"))}
        self._to = {str(int(f)): _id(a) for f, a in zip(rbc.fids, rbc.column("to_lane_group_fid"))}
        self.areas = {
            INTERSECTION: [Area(str(int(f)), INTERSECTION, g) for f, g in
                           zip(layers.layer("intersections").fids, layers.layer("intersections").geometry)],
            CARPARK_AREA: [Area(str(int(f)), CARPARK_AREA, g) for f, g in
                           zip(layers.layer("carpark_areas").fids, layers.layer("carpark_areas").geometry)],
        }
        self._interior: dict[str, list[LaneEdge]] = {}
        for lane in self.lanes.values():
            self._interior.setdefault(lane.roadblock_id, []).append(lane)
        for c in self.connectors.values():
            self._interior.setdefault(c.roadblock_id, []).append(c)

    # ---- objects
    def layer_objects(self, layer: str) -> list:
        if layer == ROADBLOCK:
            return list(self.roadblocks.values())
        if layer == ROADBLOCK_CONNECTOR:
            return list(self.roadblock_connectors.values())
        if layer == LANE:
            return list(self.lanes.values())
        if layer == LANE_CONNECTOR:
            return list(self.connectors.values())
        return list(self.areas[layer])

    def block(self, block_id: str) -> Block | None:
        """``get_map_object(id, ROADBLOCK) or get_map_object(id, ROADBLOCK_CONNECTOR)``."""
        return self.roadblocks.get(str(block_id)) or self.roadblock_connectors.get(str(block_id))

    def interior(self, block: Block) -> list[LaneEdge]:
        return list(self._interior.get(block.id, []))

    def block_edges(self, block: Block, incoming: bool) -> list[Block]:
        if block.layer == ROADBLOCK:
            ends = self._to if incoming else self._from
            return [self.roadblock_connectors[c] for c, rb in ends.items() if rb == block.id]
        other = (self._from if incoming else self._to)[block.id]
        return [self.roadblocks[other]] if other in self.roadblocks else []

    def outgoing_lanes(self, edge: LaneEdge) -> list[LaneEdge]:
        if edge.layer == LANE:
            return [self.connectors[c] for c, lane in self._exit.items() if lane == edge.id]
        entry = self._entry[edge.id]
        return [self.lanes[entry]] if entry in self.lanes else []

    # ---- queries
    def proximal(self, xy: tuple[float, float], radius: float, layer: str) -> list:
        x, y = float(xy[0]), float(xy[1])
        patch = shapely.box(x - radius, y - radius, x + radius, y + radius)
        objs = self.layer_objects(layer)
        if not objs:
            return []
        hit = shapely.intersects(np.array([o.polygon for o in objs], dtype=object), patch)
        return [o for o, h in zip(objs, hit) if h]

    def nearest(self, xy: tuple[float, float], layer: str) -> tuple[object | None, float | None]:
        """The object of ``layer`` nearest to the point (first in row order among equals) and its distance."""
        objs = self.layer_objects(layer)
        if not objs:
            return None, None
        d = shapely.distance(shapely.Point(float(xy[0]), float(xy[1])), np.array([o.polygon for o in objs], dtype=object))
        i = int(np.argsort(d, kind="stable")[0])
        return objs[i], float(d[i])
