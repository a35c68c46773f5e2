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
            patch = np.stack([c[:, 0] - radius, c[:, 1] - radius, c[:, 0] + radius, c[:, 1] + radius], axis=1)[owner]
            bounds = shapely.bounds(geoms).reshape(-1, 4)
            # bounding boxes inside the patch intersect it, boxes strictly apart do not; GEOS for the rest
            inside = ((bounds[:, 0] >= patch[:, 0]) & (bounds[:, 1] >= patch[:, 1]) & (bounds[:, 2] <= patch[:, 2])
                      & (bounds[:, 3] <= patch[:, 3]))
            apart = ((bounds[:, 2] < patch[:, 0]) | (bounds[:, 3] < patch[:, 1]) | (bounds[:, 0] > patch[:, 2])
                     | (bounds[:, 1] > patch[:, 3]))
            near = inside.copy()
            ask = ~inside & ~apart
            if ask.any():
                p = patch[ask]
                near[ask] = shapely.intersects(geoms[ask], shapely.box(p[:, 0], p[:, 1], p[:, 2], p[:, 3]))
            shapely.prepare(geoms[near])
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
    def rectangles(self) -> np.ndarray:
        """``(n_polygons, 8)``: per polygon an oriented rectangle holding all its vertices (origin = its first
        vertex, unit axis along the vertices' principal direction, min / max extent along and across it),
        a tighter box than the bounds for the roads that do not run along x or y (:func:`_inside_rectangles`)."""
        return _vertex_rectangles(self.geometries)

    @staticmethod
    def rectangles_of(maps: list[DrivableMap]) -> list[np.ndarray]:
        """:attr:`rectangles` of many maps, those not computed yet in one call."""
        todo = [m for m in maps if "rectangles" not in m.__dict__]
        if todo:
            rects = _vertex_rectangles(np.concatenate([m.geometries for m in todo]))
            for m, r in zip(todo, np.split(rects, np.cumsum([len(m.geometries) for m in todo])[:-1])):
                m.__dict__["rectangles"] = r  # where functools.cached_property keeps it
        return [m.rectangles for m in maps]

    def in_intersection(self, points: np.ndarray) -> np.ndarray:
        """``(...)`` bool: the point lies strictly inside an INTERSECTION polygon of the map."""
        if len(self.intersection_idx) == 0:
            return np.zeros(points.shape[:-1], dtype=bool)
        return self.points_in_polygons(points)[..., self.intersection_idx].any(axis=-1)


def _vertex_rectangles(geometries: np.ndarray) -> np.ndarray:
    """:attr:`DrivableMap.rectangles` of a geometry array, in one call for the polygons of many maps (each
    polygon's sums run over its own vertices in order, so the rows are the same as map by map)."""
    n = len(geometries)
    out = np.zeros((n, 8))
    out[:, 2] = 1.0
    out[:, 4::2], out[:, 5::2] = -np.inf, np.inf  # no vertices: nothing is rejected
    if n == 0:
        return out
    xy, idx = shapely.get_coordinates(geometries, return_index=True)
    count = np.bincount(idx, minlength=n)
    has = np.flatnonzero(count)
    first = np.searchsorted(idx, has)
    origin = np.zeros((n, 2))
    origin[has] = xy[first]
    d = xy - origin[idx]
    mean = np.stack([np.bincount(idx, d[:, k], minlength=n) for k in range(2)], axis=1) / np.maximum(count, 1)[:, None]
    c = d - mean[idx]
    sxx, syy, sxy = (np.bincount(idx, w, minlength=n) for w in (c[:, 0] ** 2, c[:, 1] ** 2, c[:, 0] * c[:, 1]))
    theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    out[:, :2], out[:, 2], out[:, 3] = origin, np.cos(theta), np.sin(theta)
    u, v = _along_across(d, out[idx])
    out[has, 4], out[has, 5] = np.minimum.reduceat(u, first), np.maximum.reduceat(u, first)
    out[has, 6], out[has, 7] = np.minimum.reduceat(v, first), np.maximum.reduceat(v, first)
    return out


def _along_across(d: np.ndarray, rect: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates of offsets ``d`` (from each rectangle's origin) along and across its axis."""
    return d[:, 0] * rect[:, 2] + d[:, 1] * rect[:, 3], d[:, 1] * rect[:, 2] - d[:, 0] * rect[:, 3]


# a point this far outside a polygon's vertex rectangle (computed the same way) is outside the polygon: the
# rounding of either side is ~1e-10 m at UTM coordinates, so no point inside is ever rejected
_RECT_MARGIN = 1e-6


def _inside_rectangles(x: np.ndarray, y: np.ndarray, rect: np.ndarray) -> np.ndarray:
    """``(pairs, k)``: points ``(x, y)[i, j]`` not certainly outside the polygon of ``rect[i]``. Evaluated in
    blocks of rows whose temporaries stay in cache (whole-array temporaries of a chunk are tens of MB)."""
    out = np.empty(x.shape, dtype=bool)
    step = max(1, _BLOCK // max(x.shape[1], 1))
    for i in range(0, len(x), step):
        r = rect[i:i + step]
        dx, dy = x[i:i + step] - r[:, 0, None], y[i:i + step] - r[:, 1, None]
        ax, ay = r[:, 2, None], r[:, 3, None]
        u = dx * ax
        u += dy * ay  # the same operations as _along_across
        v = dy * ax
        v -= dx * ay
        o = out[i:i + step]
        np.greater_equal(u, r[:, 4, None] - _RECT_MARGIN, out=o)
        o &= u <= r[:, 5, None] + _RECT_MARGIN
        o &= v >= r[:, 6, None] - _RECT_MARGIN
        o &= v <= r[:, 7, None] + _RECT_MARGIN
    return out


_BLOCK = 1 << 15  # elements per block of :func:`_inside_rectangles`
# (window, polygon) pairs times columns per block of :func:`ego_areas_of_maps`: 2,048 pairs of 8-box windows
# of 6 points (the block size the blocked candidate stage was tuned with), whatever the column range
_BLOCK_POINTS = 2048 * 8 * 6


def _flags(n: int, idx: np.ndarray) -> np.ndarray:
    out = np.zeros(n, dtype=bool)
    out[idx] = True
    return out


_WINDOW_STEPS = 14  # boxes per bounding-box window of a proposal in :func:`ego_areas_of_maps`
# points per ego box in :func:`ego_areas_of_maps`: the five box points (FL, RL, RR, FR, centre), the rear axle
_POINTS_PER_BOX = 6


def ego_areas_of_maps(maps: list[DrivableMap], coords: list[np.ndarray], rear_axle: list[np.ndarray]
                      ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """:meth:`DrivableMap.ego_areas` and :meth:`DrivableMap.in_intersection` (of the rear axle) for many
    scenes at once: ``coords[i]`` is ``(B_i, T, 5, 2)`` on ``maps[i]``, ``rear_axle[i]`` ``(B_i, T, 2)``.

    Candidate (point, polygon) pairs come from bounding-box tests (per window of boxes, then per point) and
    the polygon's vertex rectangle (:attr:`DrivableMap.rectangles`); the exact point-in-polygon
    test (``shapely.contains_xy`` on the prepared polygons, boundary excluded, as NAVSIM) runs once over
    the pairs of all scenes, and the flags are reduced from the hits with ``bincount``.
    """
    if not maps:
        return [], []
    if len({c.shape[1] for c in coords}) > 1:  # proposals of different lengths: one map at a time
        parts = [ego_areas_of_maps([m], [c], [r]) for m, c, r in zip(maps, coords, rear_axle)]
        return [p[0][0] for p in parts], [p[1][0] for p in parts]
    shapes = [c.shape[:2] for c in coords]
    sizes = np.array([c.shape[0] for c in coords], dtype=np.int64)
    steps = coords[0].shape[1]
    n_boxes = int(sizes.sum()) * steps
    n_poly = np.array([len(m.geometries) for m in maps], dtype=np.int64)
    poly_off = np.cumsum(n_poly) - n_poly
    geoms = np.concatenate([m.geometries for m in maps])
    bounds = np.concatenate([m.bounds for m in maps]).reshape(-1, 4)
    rect = np.concatenate(DrivableMap.rectangles_of(maps))
    win = _Windows.of(coords, rear_axle)
    # (window of a proposal, polygon of its scene) pairs whose bounding boxes meet, then (point, polygon)
    # pairs: the only pairs where the polygon can contain the point (the exact test follows, over all scenes
    # at once). A window is a few consecutive boxes: a tighter box than the whole proposal's, so far fewer
    # (point, polygon) candidates where a proposal runs along many polygons
    prop_map = np.repeat(np.arange(len(maps)), sizes * win.per_proposal)
    count = n_poly[prop_map]
    pp = np.repeat(np.arange(len(win.x)), count)
    gg = poly_off[prop_map][pp] + (np.arange(len(pp)) - (np.cumsum(count) - count)[pp])
    # the window's points a polygon matters for are one column range (centres, corners, rear axles): corners
    # for lanes and drivable polygons, centres also for on-route lanes, rear axles also for intersections;
    # the pairs grouped by range, in blocks whose temporaries stay in cache (for a chunk they are tens of MB)
    is_lane, is_drv, is_route, is_inter = (np.concatenate([getattr(m, f) for m in maps])
                                           for f in ("is_lane", "is_drivable", "is_route", "is_intersection"))
    ranges, range_of = _column_ranges(is_lane, is_drv, is_route, is_inter, win.boxes)
    order = np.argsort(range_of[gg], kind="stable")
    pp, gg = pp[order], gg[order]
    ends = np.searchsorted(range_of[gg], np.arange(len(ranges) + 1))
    parts = []
    for (c0, c1), start, stop in zip(ranges, ends[:-1], ends[1:]):
        block = max(1, _BLOCK_POINTS // max(c1 - c0, 1))
        for i in range(start, stop, block) if c1 > c0 else ():
            parts.append(win.hits(pp[i:min(i + block, stop)], gg[i:min(i + block, stop)], c0, c1, bounds, rect, geoms))
    parts = [q for q in parts if len(q[0])]
    if parts:
        point_idx, poly_idx = (np.concatenate(v) for v in zip(*parts))
    else:
        point_idx = poly_idx = np.empty(0, dtype=np.int64)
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


@dataclass
class _Windows:
    """Every proposal's boxes in windows of :data:`_WINDOW_STEPS` boxes (the last one padded with the last box):
    per window, x and y of its points (centres first, then the corners box by box, then the rear axles, so that
    the points a polygon matters for are one column range) and their bounding box."""

    x: np.ndarray  # (windows, 6 * boxes)
    y: np.ndarray
    lo: np.ndarray  # (windows, 2) min x, y
    hi: np.ndarray
    real: np.ndarray  # (window of a proposal, column): not padding
    col_box: np.ndarray  # per column: its box in the window
    col_which: np.ndarray  # per column: which point of its box
    boxes: int  # per window
    per_proposal: int  # windows
    steps: int  # boxes per proposal

    @classmethod
    def of(cls, coords: list[np.ndarray], rear_axle: list[np.ndarray]) -> _Windows:
        steps = coords[0].shape[1]
        wb = min(_WINDOW_STEPS, steps)
        n_win = -(-steps // wb)
        boxes = np.concatenate([np.concatenate(coords), np.concatenate(rear_axle)[..., None, :]], axis=-2)
        if n_win * wb > steps:
            boxes = np.concatenate([boxes, np.repeat(boxes[:, -1:], n_win * wb - steps, axis=1)], axis=1)
        boxes = boxes.reshape(-1, wb, _POINTS_PER_BOX, 2)
        points = np.concatenate([boxes[:, :, CENTER], boxes[:, :, :4].reshape(len(boxes), 4 * wb, 2),
                                 boxes[:, :, _POINTS_PER_BOX - 1]], axis=1)
        x, y = np.ascontiguousarray(points[..., 0]), np.ascontiguousarray(points[..., 1])  # rows gathered below
        col_box = np.concatenate([np.arange(wb), np.repeat(np.arange(wb), 4), np.arange(wb)])
        col_which = np.concatenate([np.full(wb, CENTER), np.tile(np.arange(4), wb), np.full(wb, _POINTS_PER_BOX - 1)])
        real = np.arange(n_win)[:, None] * wb + col_box[None] < steps
        lo = np.stack([x.min(axis=1), y.min(axis=1)], axis=1)
        hi = np.stack([x.max(axis=1), y.max(axis=1)], axis=1)
        return cls(x, y, lo, hi, real, col_box, col_which, wb, n_win, steps)

    def hits(self, pb: np.ndarray, gb: np.ndarray, c0: int, c1: int, bounds: np.ndarray, rect: np.ndarray,
             geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(point, polygon) hits among columns ``c0:c1`` of windows ``pb`` against polygons ``gb``; a point is
        ``box * 6 + which point of the box``."""
        b = bounds[gb]
        meet = ((b[:, 0] <= self.hi[pb, 0]) & (b[:, 2] >= self.lo[pb, 0]) & (b[:, 1] <= self.hi[pb, 1])
                & (b[:, 3] >= self.lo[pb, 1]))
        pb, gb, b = pb[meet], gb[meet], b[meet]
        x, y = self.x[pb, c0:c1], self.y[pb, c0:c1]  # (pairs, columns)
        near = (x >= b[:, 0, None]) & (x <= b[:, 2, None]) & (y >= b[:, 1, None]) & (y <= b[:, 3, None])
        near &= self.real[pb % self.per_proposal, c0:c1]
        near &= _inside_rectangles(x, y, rect[gb])  # the exact test only inside the polygon's vertex rectangle
        pair, kk = np.nonzero(near)
        if not len(pair):
            return pair, pair
        col, win = kk + c0, pb[pair]
        box = (win // self.per_proposal) * self.steps + (win % self.per_proposal) * self.boxes + self.col_box[col]
        hit = shapely.contains_xy(geoms[gb[pair]], x[pair, kk], y[pair, kk])
        return (box * _POINTS_PER_BOX + self.col_which[col])[hit], gb[pair][hit]


def _column_ranges(lane: np.ndarray, drv: np.ndarray, route: np.ndarray, inter: np.ndarray, wb: int
                   ) -> tuple[list[tuple[int, int]], np.ndarray]:
    """The column ranges of :class:`_Windows` that polygons are tested against (plain: corners; on-route lane:
    centres and corners; intersection: corners and rear axles; the last, empty: unused), and each polygon's
    range, from the polygons' lane, drivable, route and intersection flags. A hit the flags do not use (say, a
    centre in an intersection) is ignored by the reduction."""
    ranges = [(wb, 5 * wb), (0, 5 * wb), (wb, 6 * wb), (0, 6 * wb), (0, 0)]
    range_of = route.astype(np.int64) + 2 * inter
    range_of[~(lane | drv | route | inter)] = len(ranges) - 1
    return ranges, range_of


def _polygons(polys: list[MapPolygon]) -> np.ndarray:
    """Shapely polygons of many map polygons in one vectorised call (rings closed as ``linearrings`` does)."""
    rings = [r for p in polys for r in (p.exterior, *p.interiors)]
    if not rings:
        return np.empty(0, dtype=object)
    ring_off = np.zeros(len(rings) + 1, dtype=np.int64)
    np.cumsum([len(r) for r in rings], out=ring_off[1:])
    poly_off = np.zeros(len(polys) + 1, dtype=np.int64)
    np.cumsum([1 + len(p.interiors) for p in polys], out=poly_off[1:])
    return shapely.from_ragged_array(shapely.GeometryType.POLYGON, np.concatenate(rings), (ring_off, poly_off))
