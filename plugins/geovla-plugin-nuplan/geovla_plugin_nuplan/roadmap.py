"""nuPlan layers -> geovla's :class:`~geovla_core.maps.RoadMap`.

Mapping (nuplan-devkit's semantics):

* ``lanes_polygons`` row -> a :class:`Lane` (id = fid): centerline = its ``baseline_paths`` row,
  boundaries = the ``boundaries`` rows ``left_boundary_fid`` / ``right_boundary_fid`` (oriented along the
  baseline), ``speed_limit_mps`` (NULL -> None), ``road_id`` = its lane group (ROADBLOCK),
  ``attributes["lane_index"]`` (0 = leftmost in the driving direction); neighbours = lane index -+ 1 in
  the same lane group.
* ``lane_connectors`` row -> a :class:`Lane` inside its intersection (id = fid): polygon and boundaries
  from ``gen_lane_connectors_scaled_width_polygons``; ``exit_lane_fid`` is the lane it leaves
  (predecessor), ``entry_lane_fid`` the lane it enters (successor); ``road_id`` = its lane group
  connector (ROADBLOCK_CONNECTOR).
* ``intersections`` -> :class:`Intersection` (members: its connectors; arms: the exit lanes grouped by
  lane group); ``crosswalks`` -> :class:`Crosswalk`; ``walkways``, ``carpark_areas``, ``stop_polygons``,
  ``drivable_area`` -> :class:`Area` of type ``walkway``, ``parking``, ``stop_line``, ``drivable``.
* ``lane_groups_polygons`` / ``lane_group_connectors`` -> ``metadata["roadblocks"]`` and
  ``metadata["roadblock_connectors"]`` (id -> polygon, lane ids, links).
* ``boundary_type_fid`` -> line type: 0 dashed, 1 virtual, 2 solid, anything else unknown (the codes
  public nuPlan converters use; nuplan-devkit does not name them).
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from geovla_core.errors import MapError
from geovla_core.maps import Area, MapWarning, Crosswalk, Intersection, Lane, LaneBoundary, LineType, RoadMap

from .nuplan_map import NuPlanLayers, read_nuplan_layers

__all__ = ["BOUNDARY_TYPES", "build_road_map", "load_nuplan_map"]

BOUNDARY_TYPES = {0: LineType.DASHED, 1: LineType.VIRTUAL, 2: LineType.SOLID}
SOURCE_FORMAT = "nuplan"


def _int(v: Any) -> int | None:
    if v is None:
        return None
    if isinstance(v, float) and not np.isfinite(v):
        return None
    if isinstance(v, str):
        v = v.strip()
        if not v:
            return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return int(f) if f == int(f) else None


def _float(v: Any) -> float | None:
    if v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if np.isfinite(f) else None


def _line_xy(geom, where: str) -> np.ndarray:
    if geom is None or geom.is_empty:
        raise MapError(f"{where}: empty geometry")
    if geom.geom_type == "MultiLineString":
        geom = shapely.line_merge(geom)
    if geom.geom_type != "LineString":
        raise MapError(f"{where}: LineString expected, got {geom.geom_type}")
    return np.asarray(geom.coords, dtype=np.float64)[:, :2]


def _along(points: np.ndarray, centerline: np.ndarray) -> np.ndarray:
    """``points`` oriented in the direction of ``centerline`` (nuPlan boundaries may be shared and
    stored either way)."""
    (a0, a1), (b0, b1), (c0, c1), (d0, d1) = points[0], points[-1], centerline[0], centerline[-1]
    keep = math.hypot(a0 - c0, a1 - c1) + math.hypot(b0 - d0, b1 - d1)
    flip = math.hypot(b0 - c0, b1 - c1) + math.hypot(a0 - d0, a1 - d1)
    return points[::-1].copy() if flip < keep else points


class _Builder:
    def __init__(self, nl: NuPlanLayers) -> None:
        self.nl = nl
        self.path = nl.path
        self.boundaries: dict[int, tuple[Any, LineType]] = {}
        b = nl.layer("boundaries")
        for fid, geom, t in zip(b.fids, b.geometry, b.column("boundary_type_fid")):
            self.boundaries[int(fid)] = (geom, BOUNDARY_TYPES.get(_int(t), LineType.UNKNOWN))
        self.baselines: dict[tuple[str, int], Any] = {}
        bp = nl.layer("baseline_paths")
        for fid, geom, lane, conn in zip(bp.fids, bp.geometry, bp.column("lane_fid"), bp.column("lane_connector_fid")):
            lane_i, conn_i = _int(lane), _int(conn)
            if lane_i is not None:
                self.baselines[("lane", lane_i)] = (int(fid), geom)
            elif conn_i is not None:
                self.baselines[("connector", conn_i)] = (int(fid), geom)
            else:
                raise MapError(f"{self.path}, layer 'baseline_paths', fid {int(fid)}: neither lane_fid nor lane_connector_fid is set")

    def where(self, layer: str, fid: int) -> str:
        return f"{self.path}, layer {layer!r}, fid {fid}"

    def baseline(self, kind: str, fid: int, layer: str) -> np.ndarray:
        hit = self.baselines.get((kind, fid))
        if hit is None:
            col = "lane_fid" if kind == "lane" else "lane_connector_fid"
            raise MapError(f"{self.where(layer, fid)}: no 'baseline_paths' row with {col} = {fid}")
        return _line_xy(hit[1], f"{self.path}, layer 'baseline_paths', fid {hit[0]}")

    def boundary(self, bfid: Any, centerline: np.ndarray, layer: str, fid: int, side: str) -> LaneBoundary:
        b = _int(bfid)
        if b is None or b not in self.boundaries:
            raise MapError(f"{self.where(layer, fid)}: {side}_boundary_fid {bfid!r} names no 'boundaries' row")
        geom, t = self.boundaries[b]
        pts = _along(_line_xy(geom, f"{self.path}, layer 'boundaries', fid {b}"), centerline)
        return LaneBoundary(pts, t)

    def build(self) -> RoadMap:
        nl = self.nl
        lanes: dict[str, Lane] = {}
        polygons: dict[str, Any] = {}
        groups: dict[str, list[tuple[int, str]]] = {}
        lp = nl.layer("lanes_polygons")
        lane_type = lp.columns.get("lane_type_fid")
        for i, fid in enumerate(lp.fids):
            fid = int(fid)
            layer = "lanes_polygons"
            center = self.baseline("lane", fid, layer)
            group = _int(lp.column("lane_group_fid")[i])
            index = _int(lp.column("lane_index")[i])
            speed = _float(lp.column("speed_limit_mps")[i])
            if speed is not None and speed <= 0:
                raise MapError(f"{self.where(layer, fid)}: speed_limit_mps must be positive, got {speed}")
            bike = lane_type is not None and _int(lane_type[i]) == 1
            lanes[str(fid)] = Lane(
                id=str(fid), centerline=center,
                left=self.boundary(lp.column("left_boundary_fid")[i], center, layer, fid, "left"),
                right=self.boundary(lp.column("right_boundary_fid")[i], center, layer, fid, "right"),
                speed_limit=speed, lane_type="bicycle" if bike else "driving", drivable=not bike,
                road_id=None if group is None else str(group),
                attributes={"nuplan_layer": "lane", "lane_index": index, "lane_group": None if group is None else str(group)},
            )
            polygons[str(fid)] = lp.geometry[i]
            if group is not None and index is not None:
                groups.setdefault(str(group), []).append((index, str(fid)))
        for members in groups.values():
            members.sort()
            for (ia, a), (ib, b) in zip(members, members[1:]):
                if ib == ia + 1:
                    lanes[a].right_neighbor, lanes[b].left_neighbor = b, a

        _opposite_neighbours(lanes, polygons)
        lc = nl.layer("lane_connectors")
        cp = nl.layer("gen_lane_connectors_scaled_width_polygons")
        cp_by = {}
        for i, cfid in enumerate(cp.column("lane_connector_fid")):
            c = _int(cfid)
            if c is not None:
                cp_by[c] = i
        members: dict[str, list[str]] = {}
        for i, fid in enumerate(lc.fids):
            fid = int(fid)
            layer = "lane_connectors"
            if fid not in cp_by:
                raise MapError(f"{self.where(layer, fid)}: no 'gen_lane_connectors_scaled_width_polygons' row "
                               f"with lane_connector_fid = {fid}")
            j = cp_by[fid]
            center = self.baseline("connector", fid, layer)
            exit_l, entry_l = _int(lc.column("exit_lane_fid")[i]), _int(lc.column("entry_lane_fid")[i])
            for name, ref in (("exit_lane_fid", exit_l), ("entry_lane_fid", entry_l)):
                if ref is None or str(ref) not in lanes:
                    raise MapError(f"{self.where(layer, fid)}: {name} {ref!r} names no lane")
            speed = _float(lc.column("speed_limit_mps")[i])
            if speed is not None and speed <= 0:
                raise MapError(f"{self.where(layer, fid)}: speed_limit_mps must be positive, got {speed}")
            rbc = _int(lc.column("lane_group_connector_fid")[i])
            inter = _int(lc.column("intersection_fid")[i])
            pwhere = "gen_lane_connectors_scaled_width_polygons"
            lanes[str(fid)] = Lane(
                id=str(fid), centerline=center,
                left=self.boundary(cp.column("left_boundary_fid")[j], center, pwhere, int(cp.fids[j]), "left"),
                right=self.boundary(cp.column("right_boundary_fid")[j], center, pwhere, int(cp.fids[j]), "right"),
                speed_limit=speed, predecessors=[str(exit_l)], successors=[str(entry_l)],
                road_id=None if rbc is None else str(rbc),
                attributes={"nuplan_layer": "lane_connector", "lane_group_connector": None if rbc is None else str(rbc),
                            "intersection": None if inter is None else str(inter)},
            )
            polygons[str(fid)] = cp.geometry[j]
            lanes[str(exit_l)].successors.append(str(fid))
            lanes[str(entry_l)].predecessors.append(str(fid))
            if inter is not None:
                members.setdefault(str(inter), []).append(str(fid))
        for lane in lanes.values():  # nuPlan's own polygons: the lane's outline as the map draws it
            poly = polygons.get(lane.id)
            if poly is not None and not poly.is_empty and poly.geom_type in ("Polygon", "MultiPolygon"):
                lane.__dict__["polygon"] = poly if poly.is_valid else shapely.make_valid(poly)

        intersections = []
        it = nl.layer("intersections")
        type_col = it.columns.get("intersection_type_fid")
        known = set()
        for i, fid in enumerate(it.fids):
            iid = str(int(fid))
            known.add(iid)
            conns = members.get(iid, [])
            arms: dict[str, list[str]] = {}
            for c in conns:
                ex = lanes[c].predecessors[0]
                arms.setdefault(lanes[ex].road_id or ex, [])
                if ex not in arms[lanes[ex].road_id or ex]:
                    arms[lanes[ex].road_id or ex].append(ex)
            intersections.append(Intersection(
                iid, tuple(conns), polygon=it.geometry[i],
                incoming=tuple(tuple(sorted(v)) for _, v in sorted(arms.items())),
                attributes={"intersection_type": None if type_col is None else _int(type_col[i])}))
        for iid, conns in members.items():
            if iid not in known:  # nuplan-devkit never checks this link; keep the map, say so
                warnings.warn(f"{self.path}, layer 'lane_connectors': intersection_fid {iid} (connectors "
                              f"{', '.join(conns[:3])}{' ...' if len(conns) > 3 else ''}) names no 'intersections' row; "
                              "those connectors belong to no intersection", MapWarning, stacklevel=3)

        crosswalks = [Crosswalk(str(int(f)), g) for f, g in zip(nl.layer("crosswalks").fids, nl.layer("crosswalks").geometry)]
        areas = []
        for layer, kind in (("walkways", "walkway"), ("carpark_areas", "parking"), ("stop_polygons", "stop_line"),
                            ("drivable_area", "drivable"), ("generic_drivable_areas", "drivable")):
            lay = nl.layer(layer)
            for i, (f, g) in enumerate(zip(lay.fids, lay.geometry)):
                if g is None:
                    continue
                attrs = {"nuplan_layer": layer}
                if layer == "stop_polygons" and "stop_polygon_type_fid" in lay.columns:
                    attrs["stop_polygon_type"] = _int(lay.column("stop_polygon_type_fid")[i])
                areas.append(Area(f"{layer}:{int(f)}", g, kind, attrs))

        roadblocks = {}
        lg = nl.layer("lane_groups_polygons")
        by_group: dict[str, list[str]] = {}
        for lane in lanes.values():
            if lane.attributes["nuplan_layer"] == "lane" and lane.road_id is not None:
                by_group.setdefault(lane.road_id, []).append(lane.id)
        for f, g in zip(lg.fids, lg.geometry):
            rid = str(int(f))
            roadblocks[rid] = {"polygon": g, "lane_ids": by_group.get(rid, [])}
        rbcs = {}
        lgc = nl.layer("lane_group_connectors")
        by_rbc: dict[str, list[str]] = {}
        for lane in lanes.values():
            if lane.attributes["nuplan_layer"] == "lane_connector" and lane.road_id is not None:
                by_rbc.setdefault(lane.road_id, []).append(lane.id)
        for i, (f, g) in enumerate(zip(lgc.fids, lgc.geometry)):
            rid = str(int(f))
            rbcs[rid] = {"polygon": g, "lane_ids": by_rbc.get(rid, []),
                         "from": None if _int(lgc.column("from_lane_group_fid")[i]) is None else str(_int(lgc.column("from_lane_group_fid")[i])),
                         "to": None if _int(lgc.column("to_lane_group_fid")[i]) is None else str(_int(lgc.column("to_lane_group_fid")[i]))}
        meta = {"crs": nl.crs, "location": nl.location, "version": nl.version,
                "roadblocks": roadblocks, "roadblock_connectors": rbcs}
        return RoadMap(nl.location, SOURCE_FORMAT, str(self.path), lanes, intersections, crosswalks, None, areas, meta)


def _opposite_neighbours(lanes: dict[str, Lane], polygons: dict[str, Any]) -> None:
    """Left neighbours driven the other way: the lane (of another lane group) whose polygon holds the
    point beyond the middle of a lane's left boundary (as far beyond it as the centreline is inside) and
    whose baseline runs against it there. nuPlan stores no such link; geovla's lane counts and road
    edges need it."""
    ids = [i for i, lane in lanes.items() if polygons.get(i) is not None and lane.drivable]
    todo = [i for i in ids if lanes[i].left_neighbor is None]
    if len(ids) < 2 or not todo:
        return
    tree = shapely.STRtree([polygons[i] for i in ids])
    mid = np.array([lanes[i].point_at(lanes[i].length / 2) for i in todo]).reshape(-1, 2)
    heading = np.array([lanes[i].heading_at(lanes[i].length / 2) for i in todo], dtype=np.float64)
    left = np.array([lanes[i].left.linestring for i in todo], dtype=object)
    pts = shapely.points(mid)
    edge = shapely.get_coordinates(shapely.line_interpolate_point(left, shapely.line_locate_point(left, pts)))
    half = np.maximum(np.hypot(*(edge - mid).T), 0.5)
    normal = np.column_stack([-np.sin(heading), np.cos(heading)])
    probes = edge + normal * half[:, None]
    q, hit = tree.query(shapely.points(probes), predicate="intersects")
    for k, j in sorted(zip(q.tolist(), hit.tolist())):
        lane, other = lanes[todo[k]], lanes[ids[j]]
        if lane.left_neighbor is not None or other.id == lane.id or other.road_id == lane.road_id:
            continue
        if np.cos(other.heading_at(other.project(probes[k])) - heading[k]) < -0.5:
            lane.left_neighbor, lane.left_same_direction = other.id, False


def build_road_map(layers: NuPlanLayers) -> RoadMap:
    """The :class:`RoadMap` of already-read nuPlan layers."""
    try:
        return _Builder(layers).build()
    except ValueError as exc:  # a model-level check (e.g. a degenerate centerline) failing on a map row
        if isinstance(exc, MapError):
            raise
        raise MapError(f"{layers.path}: {exc}") from None


def load_nuplan_map(path: str | Path) -> RoadMap:
    """Read a nuPlan ``map.gpkg`` into a :class:`RoadMap` (coordinates in the map's projected CRS)."""
    return build_road_map(read_nuplan_layers(path))
