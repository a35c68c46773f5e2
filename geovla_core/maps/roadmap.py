"""``RoadMap``: a validated collection of lanes, junctions, crossings and boundaries with a spatial index."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from functools import cached_property
from typing import Any, TypeVar

import numpy as np
import shapely
from shapely import STRtree
from shapely.geometry import MultiPolygon, Polygon

from geovla_core.maps.errors import MapError, warn_repaired, where
from geovla_core.maps.geometry import Pose
from geovla_core.maps.limits import winding_rad
from geovla_core.maps.model import (
    Area,
    Crosswalk,
    Intersection,
    Lane,
    LineType,
    RoadBoundary,
)

__all__ = ["RoadMap"]

_T = TypeVar("_T")


def _by_id(items: Mapping[str, _T] | Iterable[_T] | None, kind: str, path: str | None) -> dict[str, _T]:
    if items is None:
        return {}
    if isinstance(items, Mapping):
        out = {str(k): v for k, v in items.items()}
        for k, v in out.items():
            if str(getattr(v, "id", k)) != k:
                raise MapError(f"{where(path, f'{kind} {k}')}: stored under id {k!r} but has id {v.id!r}")
        return out
    out = {}
    for item in items:
        if item.id in out:
            raise MapError(f"{where(path, f'{kind} {item.id}')}: duplicate {kind} id")
        out[item.id] = item
    return out


def _bounds_swapped(lane: Lane) -> bool:
    """True when the left bound lies to the right of the centerline and the right bound to its left
    (measured at each bound's half length)."""
    from geovla_core.maps.geometry import interpolate

    def side(b) -> float:
        return float(lane.lateral_offset(interpolate(b.points, 0.5 * b.length, b.arc)))

    return side(lane.left) < -1e-6 and side(lane.right) > 1e-6


class RoadMap:
    """A road map in metres. Construction validates it:

    * every referenced lane id (predecessor, successor, neighbour, intersection member/incoming)
      must exist, else :class:`MapError` naming the file and the referring element;
    * lane polygons that self-intersect are repaired (``make_valid``) with a
      :class:`~geovla_core.maps.errors.MapWarning` naming the lane; an empty lane polygon is a
      :class:`MapError`;
    * a lane turning through more than a full circle (its outline overlaps itself) is a :class:`MapError`;
    * a lane whose left and right bounds are swapped is read with them swapped back, with a warning.

    Lanes are kept in insertion order; ``lane_ids[i]`` is the lane of spatial-index entry ``i``.
    """

    def __init__(
        self,
        name: str,
        source_format: str,
        source_path: str | None,
        lanes: Mapping[str, Lane] | Iterable[Lane],
        intersections: Mapping[str, Intersection] | Iterable[Intersection] | None = None,
        crosswalks: Mapping[str, Crosswalk] | Iterable[Crosswalk] | None = None,
        boundaries: Mapping[str, RoadBoundary] | Iterable[RoadBoundary] | None = None,
        areas: Mapping[str, Area] | Iterable[Area] | None = None,
        metadata: dict[str, Any] | None = None,
        *,
        warn: bool = True,
    ) -> None:
        self.name = name
        self.source_format = source_format
        self.source_path = None if source_path is None else str(source_path)
        self.lanes: dict[str, Lane] = _by_id(lanes, "lane", self.source_path)
        self.intersections: dict[str, Intersection] = _by_id(intersections, "intersection", self.source_path)
        self.crosswalks: dict[str, Crosswalk] = _by_id(crosswalks, "crosswalk", self.source_path)
        self.boundaries: dict[str, RoadBoundary] = _by_id(boundaries, "boundary", self.source_path)
        self.areas: dict[str, Area] = _by_id(areas, "area", self.source_path)
        self.metadata: dict[str, Any] = dict(metadata or {})
        self._validate(warn)

    # -- validation ------------------------------------------------------------------------------
    def _where(self, element: str) -> str:
        return where(self.source_path, element)

    def _validate(self, warn: bool) -> None:
        lanes = self.lanes
        for lid, lane in lanes.items():
            for kind, refs in (("predecessor", lane.predecessors), ("successor", lane.successors)):
                for ref in refs:
                    if ref not in lanes:
                        raise MapError(f"{self._where(f'lane {lid}')}: {kind} {ref!r} does not exist")
            for kind, ref in (("left neighbour", lane.left_neighbor), ("right neighbour", lane.right_neighbor)):
                if ref is not None and ref not in lanes:
                    raise MapError(f"{self._where(f'lane {lid}')}: {kind} {ref!r} does not exist")
            turn = winding_rad(lane.segment_headings)
            if turn > 2 * np.pi + 0.05:
                raise MapError(f"{self._where(f'lane {lid}')}: turns through {np.degrees(turn):.0f} degrees over "
                               f"{lane.length:.0f} m, more than a full circle, so its outline overlaps itself")
            if _bounds_swapped(lane):
                lane.left, lane.right = lane.right, lane.left
                if warn:
                    warn_repaired(self.source_path, f"lane {lid}", "left and right bounds are swapped (the left "
                                  "bound lies right of the driving direction); read them the other way round")
            poly = lane.polygon
            if poly.is_empty or poly.area <= 0.0:
                raise MapError(f"{self._where(f'lane {lid}')}: empty lane polygon (left and right bounds coincide)")
            if lane.geometry_repaired and warn:
                warn_repaired(self.source_path, f"lane {lid}", "self-intersecting lane outline repaired")
        for iid, inter in list(self.intersections.items()):
            refs = list(inter.lane_ids) + [r for arm in inter.incoming for r in arm]
            for ref in refs:
                if ref not in lanes:
                    raise MapError(f"{self._where(f'intersection {iid}')}: lane {ref!r} does not exist")
            for ref in inter.lane_ids:
                lanes[ref].in_intersection = True
            if inter.polygon is None:
                inter.polygon = (
                    shapely.union_all([lanes[r].polygon for r in inter.lane_ids]) if inter.lane_ids else Polygon()
                )
        for kind, store in (("crosswalk", self.crosswalks), ("area", self.areas)):
            for eid, item in store.items():
                if not isinstance(item.polygon, (Polygon, MultiPolygon)):
                    raise MapError(f"{self._where(f'{kind} {eid}')}: polygon expected, got {item.polygon.geom_type}")
                if not item.polygon.is_valid:
                    from geovla_core.maps.model import polygonal

                    item.polygon = polygonal(shapely.make_valid(item.polygon))
                    if warn:
                        warn_repaired(self.source_path, f"{kind} {eid}", "invalid polygon repaired")

    # -- access ----------------------------------------------------------------------------------
    def lane(self, lane_id: str) -> Lane:
        """The lane with ``lane_id``; :class:`MapError` naming the map if unknown."""
        try:
            return self.lanes[str(lane_id)]
        except KeyError:
            raise MapError(f"{self._where(f'lane {lane_id}')}: no such lane") from None

    @cached_property
    def lane_ids(self) -> tuple[str, ...]:
        return tuple(self.lanes)

    @cached_property
    def _lane_polygons(self) -> np.ndarray:
        polys = np.array([self.lanes[i].polygon for i in self.lane_ids], dtype=object)
        shapely.prepare(polys)  # fast point-in-lane tests (intersects_xy) on long lanes
        return polys

    @cached_property
    def tree(self) -> STRtree:
        """STRtree over lane polygons; indices refer to :attr:`lane_ids`."""
        return STRtree(self._lane_polygons)

    @cached_property
    def centerline_tree(self) -> STRtree:
        """STRtree over lane centerlines (for nearest-lane look-ups off the road)."""
        return STRtree(np.array([self.lanes[i].linestring for i in self.lane_ids], dtype=object))

    @cached_property
    def _segments(self) -> dict[str, Any]:
        """Every centerline segment of every lane in flat arrays, with an STRtree over them, so a
        point query touches only the few segments nearby (long lanes have thousands)."""
        a, d, lane, s0, head = [], [], [], [], []
        for k, lid in enumerate(self.lane_ids):
            c = self.lanes[lid].centerline
            a.append(c[:-1])
            d.append(np.diff(c, axis=0))
            lane.append(np.full(len(c) - 1, k))
            s0.append(self.lanes[lid].arc[:-1])
            head.append(self.lanes[lid].segment_headings)
        a_arr, d_arr = np.concatenate(a), np.concatenate(d)
        lines = shapely.linestrings(np.stack([a_arr, a_arr + d_arr], axis=1))
        return {"a": a_arr, "d": d_arr, "l2": np.einsum("ij,ij->i", d_arr, d_arr), "lane": np.concatenate(lane),
                "s0": np.concatenate(s0), "heading": np.concatenate(head), "tree": STRtree(lines)}

    def locate_near(self, xy: np.ndarray | tuple[float, float], radius: float) -> dict[str, np.ndarray]:
        """Lanes whose centerline passes within about ``radius`` of ``xy`` (a square search), each with
        its closest centerline point. Returns arrays ``lane`` (index into :attr:`lane_ids`), ``s``,
        ``lateral`` (+ left), ``distance`` and ``heading`` (of the closest segment), one entry per lane."""
        x, y = float(xy[0]), float(xy[1])
        empty = {k: np.empty(0) for k in ("s", "lateral", "distance", "heading")} | {"lane": np.empty(0, int)}
        if not self.lanes:
            return empty
        seg = self._segments
        idx = seg["tree"].query(shapely.box(x - radius, y - radius, x + radius, y + radius))
        if len(idx) == 0:
            return empty
        a, d, l2 = seg["a"][idx], seg["d"][idx], seg["l2"][idx]
        rel = np.array([x, y]) - a
        t = np.clip(np.einsum("ij,ij->i", rel, d) / np.where(l2 > 0, l2, 1.0), 0.0, 1.0)
        off = rel - t[:, None] * d
        dist2 = np.einsum("ij,ij->i", off, off)
        lane = seg["lane"][idx]
        order = np.lexsort((dist2, lane))
        _, first = np.unique(lane[order], return_index=True)
        pick = order[first]
        dist = np.sqrt(dist2[pick])
        cross = d[pick, 0] * rel[pick, 1] - d[pick, 1] * rel[pick, 0]
        return {"lane": lane[pick], "s": seg["s0"][idx[pick]] + t[pick] * np.sqrt(l2[pick]),
                "lateral": np.where(cross >= 0, dist, -dist), "distance": dist, "heading": seg["heading"][idx[pick]]}

    def lanes_at(self, xy: np.ndarray | tuple[float, float], *, drivable_only: bool = False) -> list[str]:
        """Ids of lanes whose polygon covers the point ``xy``."""
        if not self.lanes:
            return []
        idx = self.tree.query(shapely.points(np.asarray(xy, dtype=np.float64)), predicate="intersects")
        ids = [self.lane_ids[i] for i in np.sort(idx)]
        return [i for i in ids if self.lanes[i].drivable] if drivable_only else ids

    def lanes_at_points(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised :meth:`lanes_at`: arrays ``(point_index, lane_index)`` of all covering pairs."""
        if not self.lanes:
            return np.empty(0, int), np.empty(0, int)
        pi, li = self.tree.query(shapely.points(np.asarray(points, dtype=np.float64)), predicate="intersects")
        return pi, li

    def lanes_near(self, xy: np.ndarray | tuple[float, float], radius: float) -> list[str]:
        """Ids of lanes whose polygon comes within ``radius`` of ``xy``."""
        if not self.lanes:
            return []
        idx = self.tree.query(shapely.points(np.asarray(xy, dtype=np.float64)), predicate="dwithin", distance=radius)
        return [self.lane_ids[i] for i in np.sort(idx)]

    def nearest_lane(self, xy: np.ndarray | tuple[float, float]) -> str:
        """Id of the lane whose centerline is closest to ``xy``."""
        if not self.lanes:
            raise MapError(f"{self._where('')}: map has no lanes")
        return self.lane_ids[int(self.centerline_tree.nearest(shapely.points(np.asarray(xy, dtype=float))))]

    # -- derived geometry ------------------------------------------------------------------------
    @cached_property
    def drivable_area(self) -> Polygon | MultiPolygon:
        """Union of all drivable lanes' polygons and of the intersections' polygons."""
        geoms = [lane.polygon for lane in self.lanes.values() if lane.drivable]
        geoms += [i.polygon for i in self.intersections.values() if i.polygon is not None]
        return shapely.union_all(geoms) if geoms else Polygon()

    @cached_property
    def road_edges(self) -> tuple[RoadBoundary, ...]:
        """Road boundaries: the source's :attr:`boundaries` if it gave any, else the outer bounds of
        drivable lanes that have no neighbour on that side (ids ``"<lane>:left"``/``"<lane>:right"``)."""
        if self.boundaries:
            return tuple(self.boundaries.values())
        out = []
        for lane in self.lanes.values():
            if not lane.drivable or lane.in_intersection:
                continue
            if lane.left_neighbor is None:
                out.append(RoadBoundary(f"{lane.id}:left", lane.left.points, _edge_type(lane.left.line_type)))
            if lane.right_neighbor is None:
                out.append(RoadBoundary(f"{lane.id}:right", lane.right.points, _edge_type(lane.right.line_type)))
        return tuple(out)

    @cached_property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` over all lanes, crossings, areas and boundaries."""
        geoms = list(self._lane_polygons) + [c.polygon for c in self.crosswalks.values()]
        geoms += [a.polygon for a in self.areas.values()] + [b.linestring for b in self.boundaries.values()]
        if not geoms:
            return (0.0, 0.0, 0.0, 0.0)
        b = shapely.bounds(np.array(geoms, dtype=object))
        return (float(np.nanmin(b[:, 0])), float(np.nanmin(b[:, 1])), float(np.nanmax(b[:, 2])), float(np.nanmax(b[:, 3])))

    @property
    def total_lane_length(self) -> float:
        """Sum of all lane centerline lengths (m)."""
        return float(sum(lane.length for lane in self.lanes.values()))

    def view(self, pose: Pose, radius: float) -> RoadMap:
        """A new map cropped to a disc of ``radius`` m around ``pose`` and expressed in its ego frame
        (x forward, y left). Lanes are cut at the cross-sections where the disc leaves them; links to
        lanes outside the view are dropped."""
        from geovla_core.maps.view import crop_to_ego

        return RoadMap(self.name, self.source_format, self.source_path, *crop_to_ego(self, pose, radius), warn=False)

    def __repr__(self) -> str:
        return (
            f"RoadMap({self.name!r}, {self.source_format}, lanes={len(self.lanes)}, "
            f"intersections={len(self.intersections)}, crosswalks={len(self.crosswalks)})"
        )


def _edge_type(t: LineType) -> LineType:
    """An outer lane bound is a road edge: unmarked/unknown outer bounds count as road border."""
    return LineType.ROAD_BORDER if t in (LineType.UNKNOWN, LineType.VIRTUAL) else t
