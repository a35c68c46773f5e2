"""The map part of NAVSIM's scorer: which polygons contain the ego's corners and centre.

Mirrors ``PDMDrivableMap`` as PDM-Closed builds it: roadblocks, their lanes, the lane connectors of
roadblock connectors (not the connector polygons themselves), intersections and car parks whose geometry
intersects the 200 m square around the ego centre. Quirk 4: only ROADBLOCK, INTERSECTION and CARPARK_AREA
count as drivable for DAC; a point on a polygon boundary is outside (``contains``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import shapely

from .constants import DRIVABLE_LAYERS, LANE_LAYERS, MAP_RADIUS
from .ego_box import CENTER
from .scene import MapPolygon

MULTIPLE_LANES, NON_DRIVABLE_AREA, ONCOMING_TRAFFIC = range(3)


@dataclass
class DrivableMap:
    tokens: list[str]
    layers: list[str]
    geometries: np.ndarray
    lane_idx: np.ndarray  # indices of LANE / LANE_CONNECTOR polygons
    drivable_idx: np.ndarray  # indices of polygons counting for DAC
    on_route_idx: np.ndarray  # lanes / lane connectors on the route
    intersection_idx: np.ndarray

    bounds: np.ndarray | None = None  # (n, 4) minx, miny, maxx, maxy (computed when not given)

    @classmethod
    def build_many(cls, scenes_polygons: list[tuple[MapPolygon, ...] | list[MapPolygon]], centers_xy: np.ndarray,
                   routes: list[tuple[str, ...] | list[str]], radius: float = MAP_RADIUS) -> list[DrivableMap]:
        """:meth:`build` for many scenes: every scene's polygons made, tested against its patch, prepared
        and measured in one shapely call each."""
        kept = [[p for p in ps if p.layer != "ROADBLOCK_CONNECTOR"] for ps in scenes_polygons]
        flat = [p for ps in kept for p in ps]
        geoms = _polygons(flat)
        owner = np.repeat(np.arange(len(kept)), [len(ps) for ps in kept])
        if len(geoms):
            c = np.asarray(centers_xy, dtype=np.float64).reshape(-1, 2)
            patches = shapely.box(c[:, 0] - radius, c[:, 1] - radius, c[:, 0] + radius, c[:, 1] + radius)
            near = shapely.intersects(geoms, patches[owner])
            shapely.prepare(geoms[near])
            bounds = np.full((len(geoms), 4), np.nan)
            bounds[near] = shapely.bounds(geoms[near]).reshape(-1, 4)
        else:
            near = np.zeros(0, dtype=bool)
            bounds = np.empty((0, 4))
        out, start = [], 0
        for ps, route in zip(kept, routes):
            sl = slice(start, start + len(ps))
            start += len(ps)
            sel = near[sl]
            out.append(cls._of(
                [p for p, n in zip(ps, sel) if n], geoms[sl][sel], route, bounds[sl][sel]))
        return out

    @classmethod
    def _of(cls, kept: list[MapPolygon], geoms: np.ndarray, route_lane_ids, bounds: np.ndarray | None = None
            ) -> DrivableMap:
        layers = [p.layer for p in kept]
        tokens = [p.id for p in kept]
        route = set(route_lane_ids)
        lane_idx = np.array([i for i, l in enumerate(layers) if l in LANE_LAYERS], dtype=np.int64)
        return cls(
            tokens=tokens,
            layers=layers,
            geometries=geoms,
            lane_idx=lane_idx,
            drivable_idx=np.array([i for i, l in enumerate(layers) if l in DRIVABLE_LAYERS], dtype=np.int64),
            on_route_idx=np.array([i for i in lane_idx if tokens[i] in route], dtype=np.int64),
            intersection_idx=np.array([i for i, l in enumerate(layers) if l == "INTERSECTION"], dtype=np.int64),
            bounds=bounds,
        )

    @classmethod
    def build(cls, polygons: tuple[MapPolygon, ...] | list[MapPolygon], center_xy: tuple[float, float],
              route_lane_ids: tuple[str, ...] | list[str], radius: float = MAP_RADIUS) -> DrivableMap:
        return cls.build_many([polygons], np.array([center_xy], dtype=np.float64), [route_lane_ids], radius)[0]

    def __post_init__(self) -> None:
        n = len(self.geometries)
        if self.bounds is None:
            shapely.prepare(self.geometries)
            self.bounds = shapely.bounds(self.geometries).reshape(n, 4)
        self.is_lane, self.is_drivable, self.is_route, self.is_intersection = (
            _flags(n, idx) for idx in (self.lane_idx, self.drivable_idx, self.on_route_idx, self.intersection_idx))

    @functools.cached_property
    def tree(self) -> shapely.STRtree:
        return shapely.STRtree(self.geometries)

    def points_in_polygons(self, points: np.ndarray) -> np.ndarray:
        """``(..., n_polygons)`` bool: polygon ``j`` contains point ``...`` (boundary excluded)."""
        flat = points.reshape(-1, 2)
        out = np.zeros((len(flat), len(self.geometries)), dtype=bool)
        if len(flat) and len(self.geometries):
            # candidates: polygons meeting the points' bounding box; then prepared point-in-polygon
            # (shapely.contains_xy is what NAVSIM's shapely.vectorized.contains became in shapely 2)
            lo, hi = flat.min(axis=0), flat.max(axis=0)
            cand = self.tree.query(shapely.box(lo[0], lo[1], hi[0], hi[1]))
            if len(cand):
                out[:, cand] = shapely.contains_xy(self.geometries[cand][None, :], flat[:, 0, None], flat[:, 1, None])
        return out.reshape(points.shape[:-1] + (len(self.geometries),))

    def ego_areas(self, coords: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """From ``(B, T, 5, 2)`` ego coords: ``(B, T, 3)`` flags (multiple lanes, non-drivable area,
        oncoming traffic) and the raw ``(B, T, 5, n_polygons)`` membership."""
        inside = self.points_in_polygons(coords)
        corners, center = inside[..., :4, :], inside[..., CENTER, :]
        areas = np.zeros(coords.shape[:2] + (3,), dtype=bool)
        lanes = corners[..., self.lane_idx]  # (B, T, 4, n_lanes)
        per_lane = lanes.sum(axis=-2)  # corners inside each lane
        # quirk 3: >1 lane polygon holds a corner and none holds all four
        areas[..., MULTIPLE_LANES] = ((per_lane > 0).sum(axis=-1) > 1) & np.all(per_lane != 4, axis=-1)
        areas[..., NON_DRIVABLE_AREA] = corners[..., self.drivable_idx].any(axis=-1).sum(axis=-1) < 4
        areas[..., ONCOMING_TRAFFIC] = center[..., self.on_route_idx].sum(axis=-1) == 0
        return areas, inside

    def candidate_pairs(self, points: np.ndarray, wanted: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(point index, polygon index)`` pairs whose bounding boxes meet: the only pairs where a polygon
        can contain the point (the exact test is left to the caller, batched over many maps). ``wanted``:
        an optional ``(n_points, n_polygons)`` bool mask of the pairs the caller needs at all."""
        if len(points) == 0 or len(self.geometries) == 0:
            empty = np.empty(0, dtype=np.int64)
            return empty, empty
        x, y = points[:, 0, None], points[:, 1, None]
        b = self.bounds
        near = (x >= b[:, 0]) & (x <= b[:, 2]) & (y >= b[:, 1]) & (y <= b[:, 3])
        if wanted is not None:
            near &= wanted
        return np.nonzero(near)

    @functools.cached_property
    def wanted_by_point(self) -> np.ndarray:
        """``(6, n_polygons)``: which polygons matter for each of the six box points of
        :func:`ego_areas_of_maps` (corners: lanes and drivable polygons; centre: on-route lanes; rear axle:
        intersections)."""
        corner = self.is_lane | self.is_drivable
        return np.stack([corner, corner, corner, corner, self.is_route, self.is_intersection])

    def in_intersection(self, points: np.ndarray) -> np.ndarray:
        """``(...)`` bool: the point lies strictly inside an INTERSECTION polygon of the map."""
        if len(self.intersection_idx) == 0:
            return np.zeros(points.shape[:-1], dtype=bool)
        return self.points_in_polygons(points)[..., self.intersection_idx].any(axis=-1)


def _flags(n: int, idx: np.ndarray) -> np.ndarray:
    out = np.zeros(n, dtype=bool)
    out[idx] = True
    return out


# points per ego box in :func:`ego_areas_of_maps`: the five box points (FL, RL, RR, FR, centre), the rear axle
_POINTS_PER_BOX = 6


def ego_areas_of_maps(maps: list[DrivableMap], coords: list[np.ndarray], rear_axle: list[np.ndarray]
                      ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """:meth:`DrivableMap.ego_areas` and :meth:`DrivableMap.in_intersection` (of the rear axle) for many
    scenes at once: ``coords[i]`` is ``(B_i, T, 5, 2)`` on ``maps[i]``, ``rear_axle[i]`` ``(B_i, T, 2)``.

    Candidate (point, polygon) pairs come from a bounding-box test per map; the exact point-in-polygon
    test (``shapely.contains_xy`` on the prepared polygons, boundary excluded, as NAVSIM) runs once over
    the pairs of all scenes, and the flags are reduced from the hits with ``bincount``.
    """
    pts_all, poly_all, box_off, flags = [], [], 0, []
    lane_l, drv_l, route_l, inter_l = [], [], [], []
    geoms, poly_off = [], 0
    shapes = []
    for m, c, r in zip(maps, coords, rear_axle):
        boxes = c.shape[:2]
        pts = np.concatenate([c, r[..., None, :]], axis=-2).reshape(-1, 2)
        wanted = np.tile(m.wanted_by_point, (boxes[0] * boxes[1], 1))
        pi, gi = m.candidate_pairs(pts, wanted)
        pts_all.append(pts[pi])
        poly_all.append(gi + poly_off)
        flags.append(pi + box_off * _POINTS_PER_BOX)
        geoms.append(m.geometries)
        lane_l.append(m.is_lane)
        drv_l.append(m.is_drivable)
        route_l.append(m.is_route)
        inter_l.append(m.is_intersection)
        poly_off += len(m.geometries)
        box_off += boxes[0] * boxes[1]
        shapes.append(boxes)
    n_boxes = box_off
    point_idx = np.concatenate(flags) if flags else np.empty(0, dtype=np.int64)
    poly_idx = np.concatenate(poly_all) if poly_all else np.empty(0, dtype=np.int64)
    if len(point_idx):
        xy = np.concatenate(pts_all)
        hit = shapely.contains_xy(np.concatenate(geoms)[poly_idx], xy[:, 0], xy[:, 1])
        point_idx, poly_idx = point_idx[hit], poly_idx[hit]
    is_lane, is_drv, is_route, is_inter = (np.concatenate(v) if v else np.empty(0, dtype=bool)
                                           for v in (lane_l, drv_l, route_l, inter_l))
    box, which = point_idx // _POINTS_PER_BOX, point_idx % _POINTS_PER_BOX
    corner = which < 4

    def any_per_point(mask: np.ndarray) -> np.ndarray:  # (n_boxes, 6): point inside some polygon of ``mask``
        out = np.zeros(n_boxes * _POINTS_PER_BOX, dtype=bool)
        out[point_idx[mask]] = True
        return out.reshape(n_boxes, _POINTS_PER_BOX)

    areas = np.zeros((n_boxes, 3), dtype=bool)
    # quirk 3: more than one lane polygon holds a corner and none holds all four
    sel = corner & is_lane[poly_idx]
    key = box[sel] * max(len(is_lane), 1) + poly_idx[sel]
    keys, counts = np.unique(key, return_counts=True)
    key_box = keys // max(len(is_lane), 1)
    touched = np.bincount(key_box, minlength=n_boxes)
    full = np.bincount(key_box, weights=counts == 4, minlength=n_boxes) > 0
    areas[:, MULTIPLE_LANES] = (touched > 1) & ~full
    areas[:, NON_DRIVABLE_AREA] = any_per_point(corner & is_drv[poly_idx])[:, :4].sum(axis=-1) < 4
    areas[:, ONCOMING_TRAFFIC] = ~any_per_point((which == CENTER) & is_route[poly_idx])[:, CENTER]
    in_inter = any_per_point((which == _POINTS_PER_BOX - 1) & is_inter[poly_idx])[:, -1]
    out_a, out_i, start = [], [], 0
    for b, t in shapes:
        out_a.append(areas[start:start + b * t].reshape(b, t, 3))
        out_i.append(in_inter[start:start + b * t].reshape(b, t))
        start += b * t
    return out_a, out_i


def _polygons(polys: list[MapPolygon]) -> np.ndarray:
    """Shapely polygons of many map polygons in two vectorised calls (rings, then polygons of rings)."""
    rings = [r for p in polys for r in (p.exterior, *p.interiors)]
    if not rings:
        return np.empty(0, dtype=object)
    ring_idx = np.repeat(np.arange(len(rings)), [len(r) for r in rings])
    shells = shapely.linearrings(np.concatenate(rings), indices=ring_idx)
    poly_idx = np.repeat(np.arange(len(polys)), [1 + len(p.interiors) for p in polys])
    return shapely.polygons(shells, indices=poly_idx)
