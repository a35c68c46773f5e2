"""What the camera draws of a :class:`RoadMap`, prepared once per map: drivable surface, walkways,
lane markings split by line type (dashes cut along arc length), curbs, road borders and crosswalks.

Marking rules (maps often leave line types unknown):

* ``solid`` / ``dashed`` boundaries are drawn as such; ``virtual`` boundaries are never drawn;
* an ``unknown`` boundary between two same-direction lanes is drawn dashed, between opposite-direction
  lanes solid; inside intersections unknown boundaries are not drawn;
* the outer edges of the road come from :attr:`RoadMap.road_edges`: ``curb`` and ``road_border`` edges
  are drawn as curb / border strips, ``solid`` / ``dashed`` edges as markings (junction lanes, which
  ``road_edges`` leaves out, paint their explicitly typed outer lines themselves);
* a boundary shared by two lanes is drawn once.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.spatial import cKDTree
from shapely.geometry import Polygon

from geovla_core.maps import LineType, RoadMap
from geovla_core.maps.geometry import arc_lengths, substring

__all__ = ["DASH_LENGTH_M", "DASH_GAP_M", "MARKING_WIDTH_M", "MapLayers", "map_layers", "dash_pieces"]

DASH_LENGTH_M = 3.0
DASH_GAP_M = 6.0
MARKING_WIDTH_M = 0.15
CURB_WIDTH_M = 0.3
BORDER_WIDTH_M = 0.3
# class codes of painted lines (the same numbers as render.Label)
LABEL_BORDER, LABEL_CURB, LABEL_DASHED, LABEL_SOLID = 5, 6, 7, 8


def dash_pieces(points: np.ndarray, on: float = DASH_LENGTH_M, off: float = DASH_GAP_M) -> list[np.ndarray]:
    """The painted pieces of a dashed line: ``on`` metres every ``on + off`` metres of arc length,
    starting with paint at the line's first point."""
    cum = arc_lengths(points)
    starts = np.arange(0.0, cum[-1], on + off)
    return [substring(points, s, min(s + on, cum[-1]), cum) for s in starts if min(s + on, cum[-1]) - s > 0.05]


SAMPLE_SPACING_M = 0.1


def _densify(points: np.ndarray, step: float) -> np.ndarray:
    cum = arc_lengths(points)
    n = max(int(np.ceil(cum[-1] / step)) + 1, 2)
    s = np.linspace(0.0, cum[-1], n)
    return np.column_stack([np.interp(s, cum, points[:, 0]), np.interp(s, cum, points[:, 1])])


CELL_M = 0.5  # cell of the near-line raster
NEAR_CELLS = 3  # the raster tells Chebyshev cell distances 0 .. NEAR_CELLS from the nearest sample's cell


@dataclass
class _NearRaster:
    """Per map, for each ``CELL_M`` cell: the Chebyshev distance (in cells) to the nearest cell holding a
    line sample, up to ``NEAR_CELLS`` (255 beyond). A point ``d`` metres from a sample is at most
    ``ceil(d / CELL_M)`` cells from it, so a point whose cell is farther than that for its largest
    tolerance cannot be on a line: the KD-tree is asked only about the others (same answers)."""

    origin: np.ndarray
    level: np.ndarray  # (rows, cols) uint8

    @classmethod
    def of(cls, pts: np.ndarray) -> "_NearRaster":
        origin = np.floor(pts.min(axis=0) / CELL_M) * CELL_M - (NEAR_CELLS + 1) * CELL_M
        ij = np.floor((pts - origin) / CELL_M).astype(np.int64)
        shape = tuple(ij.max(axis=0)[::-1] + NEAR_CELLS + 2)
        occ = np.zeros(shape, dtype=bool)
        occ[ij[:, 1], ij[:, 0]] = True
        level = np.full(shape, 255, dtype=np.uint8)
        level[occ] = 0
        for k in range(1, NEAR_CELLS + 1):  # grow by one cell in each direction (3 x 3 square), separably
            grown = occ.copy()
            grown[1:] |= occ[:-1]
            grown[:-1] |= occ[1:]
            occ = grown.copy()
            occ[:, 1:] |= grown[:, :-1]
            occ[:, :-1] |= grown[:, 1:]
            level[occ & (level == 255)] = k
        return cls(origin, level)

    def may_be_within(self, xy: np.ndarray, tol: np.ndarray) -> np.ndarray:
        """False only where no sample can lie within ``tol`` of the point (True is "ask the tree")."""
        need = np.floor(tol / CELL_M + 1e-6) + 1  # >= ceil(tol / CELL_M), with a margin for rounding
        ij = np.floor((xy - self.origin) / CELL_M)
        rows, cols = self.level.shape
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < cols) & (ij[:, 1] >= 0) & (ij[:, 1] < rows)
        lvl = np.full(len(xy), 255, dtype=np.uint8)  # outside the raster: more than NEAR_CELLS away
        k = np.flatnonzero(inside)
        lvl[k] = self.level[ij[k, 1].astype(np.int64), ij[k, 0].astype(np.int64)]
        return (lvl <= need) | (need > NEAR_CELLS)


@dataclass
class _LineClasses:
    """All painted line classes in one KD-tree: a ground point takes the class of the nearest line
    sample when it lies within that class's half width (or half the pixel footprint)."""

    tree: cKDTree | None
    label: np.ndarray  # class code of each sample
    half_width: np.ndarray  # per class code
    near: _NearRaster | None = None

    @classmethod
    def of(cls, classes: list[tuple[int, float, list[np.ndarray]]]) -> "_LineClasses":
        pts, lab = [], []
        half = np.zeros(max([c for c, _, _ in classes] + [0]) + 1)
        for code, width, lines in classes:
            half[code] = width / 2.0
            for line in lines:
                d = _densify(line, SAMPLE_SPACING_M)
                pts.append(d)
                lab.append(np.full(len(d), code, dtype=np.uint8))
        if not pts:
            return cls(None, np.zeros(0, np.uint8), half)
        pts = np.concatenate(pts)
        return cls(cKDTree(pts), np.concatenate(lab), half, _NearRaster.of(pts))

    def classify(self, xy: np.ndarray, footprint_half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(mask, code)``: points that lie on a painted line, and the line's class code (valid where
        ``mask``)."""
        if self.tree is None or len(xy) == 0:
            return np.zeros(len(xy), dtype=bool), np.zeros(len(xy), dtype=np.uint8)
        tol_max = np.sqrt(np.maximum(self.half_width.max(), footprint_half) ** 2 + (SAMPLE_SPACING_M / 2.0) ** 2)
        bound = float(np.max(tol_max))
        ask = np.flatnonzero(self.near.may_be_within(xy, tol_max))
        mask = np.zeros(len(xy), dtype=bool)
        code = np.zeros(len(xy), dtype=np.uint8)
        if len(ask):
            d, i = self.tree.query(xy[ask], k=1, distance_upper_bound=bound)
            found = np.isfinite(d)
            c = np.zeros(len(ask), dtype=np.uint8)
            c[found] = self.label[i[found]]
            tol = np.sqrt(np.maximum(self.half_width[c], footprint_half[ask]) ** 2 + (SAMPLE_SPACING_M / 2.0) ** 2)
            mask[ask] = found & (d <= tol)
            code[ask] = c
        return mask, code


@dataclass
class _Polys:
    """A union of polygons, prepared for fast point-in-polygon tests."""

    geom: object

    @classmethod
    def of(cls, polys: list) -> "_Polys":
        polys = [p for p in polys if p is not None and not p.is_empty]
        g = shapely.union_all(polys) if polys else Polygon()
        shapely.prepare(g)
        return cls(g)

    def contains(self, xy: np.ndarray) -> np.ndarray:
        if self.geom.is_empty or len(xy) == 0:
            return np.zeros(len(xy), dtype=bool)
        return shapely.contains_xy(self.geom, xy[:, 0], xy[:, 1])


@dataclass
class _Crosswalk:
    polygon: _Polys
    origin: np.ndarray
    axis: np.ndarray  # unit vector along the long side: zebra bars alternate along it


@dataclass
class MapLayers:
    """Geometry to render, in map coordinates."""

    drivable: _Polys
    walkway: _Polys
    lines: _LineClasses
    crosswalks: list[_Crosswalk]
    dashed_full: list[np.ndarray]  # the dashed lines before cutting (for tests and the bird's-eye view)
    solid_lines: list[np.ndarray]


def _marking_type(rmap: RoadMap, lane, side: str) -> LineType | None:
    """Line type to paint for ``lane``'s ``side`` boundary, or None (not painted here)."""
    bound = lane.left if side == "left" else lane.right
    nb = lane.left_neighbor if side == "left" else lane.right_neighbor
    same = lane.left_same_direction if side == "left" else lane.right_same_direction
    t = bound.line_type
    if nb is None:  # an outer edge: painted from road_edges, which leaves out junction lanes
        return t if lane.in_intersection and t in (LineType.SOLID, LineType.DASHED) else None
    # drawn once: the right bound of a lane equals the left bound of its same-direction right neighbour;
    # of two opposite lanes sharing a left bound, the smaller id paints it
    if side == "right" and same:
        return None
    if side == "left" and not same and str(nb) < lane.id:
        return None
    if t in (LineType.SOLID, LineType.DASHED):
        return t
    if t in (LineType.CURB, LineType.ROAD_BORDER):
        return t
    if t == LineType.VIRTUAL or lane.in_intersection:
        return None
    return LineType.DASHED if same else LineType.SOLID


def _build(rmap: RoadMap) -> MapLayers:
    solid: list[np.ndarray] = []
    dashed_full: list[np.ndarray] = []
    curbs: list[np.ndarray] = []
    borders: list[np.ndarray] = []

    def add(points: np.ndarray, t: LineType) -> None:
        target = {LineType.SOLID: solid, LineType.DASHED: dashed_full, LineType.CURB: curbs,
                  LineType.ROAD_BORDER: borders}.get(t)
        if target is not None:
            target.append(points)

    for lane in rmap.lanes.values():
        if not lane.drivable:
            continue
        for side in ("left", "right"):
            t = _marking_type(rmap, lane, side)
            if t is not None:
                add((lane.left if side == "left" else lane.right).points, t)
    for edge in rmap.road_edges:
        add(edge.points, edge.line_type)
    dashes = [piece for line in dashed_full for piece in dash_pieces(line)]
    walk = [lane.polygon for lane in rmap.lanes.values() if not lane.drivable]
    walk += [a.polygon for a in rmap.areas.values() if a.area_type not in ("parking", "drivable", "stop_line")]
    drivable = [rmap.drivable_area] + [a.polygon for a in rmap.areas.values() if a.area_type in ("parking", "drivable")]
    crosswalks = []
    for c in rmap.crosswalks.values():
        rect = c.polygon.minimum_rotated_rectangle
        pts = np.asarray(rect.exterior.coords)[:4] if hasattr(rect, "exterior") else np.zeros((4, 2))
        e1, e2 = pts[1] - pts[0], pts[2] - pts[1]
        axis = e1 if np.linalg.norm(e1) >= np.linalg.norm(e2) else e2
        axis = axis / max(np.linalg.norm(axis), 1e-9)
        crosswalks.append(_Crosswalk(_Polys.of([c.polygon]), pts[0], axis))
    return MapLayers(
        drivable=_Polys.of(drivable), walkway=_Polys.of(walk),
        lines=_LineClasses.of([(LABEL_BORDER, BORDER_WIDTH_M, borders), (LABEL_CURB, CURB_WIDTH_M, curbs),
                               (LABEL_DASHED, MARKING_WIDTH_M, dashes), (LABEL_SOLID, MARKING_WIDTH_M, solid)]),
        crosswalks=crosswalks, dashed_full=dashed_full, solid_lines=solid,
    )


_CACHE: "weakref.WeakKeyDictionary[RoadMap, MapLayers]" = weakref.WeakKeyDictionary()


def map_layers(rmap: RoadMap) -> MapLayers:
    """The render layers of ``rmap`` (built on first use, then cached while the map lives)."""
    layers = _CACHE.get(rmap)
    if layers is None:
        layers = _CACHE[rmap] = _build(rmap)
    return layers
