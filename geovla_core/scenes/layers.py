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
from dataclasses import dataclass, replace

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


CELL_M = 0.5  # cell of the map's render rasters
NEAR_CELLS = 3  # the raster tells Chebyshev cell distances 0 .. NEAR_CELLS from the nearest sample's cell
EDGE_MARGIN_M = 1e-6  # a cell this close to a polygon edge counts as touching it (>> rounding of cell indices)


@dataclass(frozen=True)
class _Grid:
    """The ``CELL_M`` cells of a map's render rasters: ``shape`` (rows, cols) from ``origin``, with
    ``NEAR_CELLS + 1`` cells beyond every layer on each side, so the outermost cells are far from all of
    them and a point outside the grid is looked up in the outermost cell nearest to it."""

    origin: np.ndarray
    shape: tuple[int, int]

    @classmethod
    def around(cls, lo: np.ndarray, hi: np.ndarray) -> "_Grid":
        pad = NEAR_CELLS + 1
        origin = np.floor(np.asarray(lo, np.float64) / CELL_M) * CELL_M - pad * CELL_M
        cols, rows = (np.floor((np.asarray(hi, np.float64) - origin) / CELL_M).astype(np.int64) + pad + 1).tolist()
        return cls(origin, (rows, cols))

    def cell_ij(self, xy: np.ndarray) -> np.ndarray:
        """``(N, 2)`` column and row of each point's cell (unclipped)."""
        return np.floor((xy - self.origin) / CELL_M).astype(np.int64)

    def cells(self, xy: np.ndarray) -> np.ndarray:
        """Flat index (row-major) of each point's cell, points outside the grid clipped onto its border.
        A NaN coordinate goes to the first row / column: border cells, outside every polygon and beyond
        ``NEAR_CELLS`` of every line, as GEOS answers for NaN (its cast to int would wrap the index)."""
        rows, cols = self.shape
        ij = np.nan_to_num(np.floor((xy - self.origin) / CELL_M), nan=-1.0, posinf=np.inf, neginf=-np.inf)
        col = np.clip(ij[:, 0], 0, cols - 1).astype(np.intp)
        row = np.clip(ij[:, 1], 0, rows - 1).astype(np.intp)
        return row * cols + col


def _near_levels(grid: _Grid, pts: np.ndarray) -> np.ndarray:
    """Per cell of ``grid`` (flat): the Chebyshev distance (in cells) to the nearest cell holding a line
    sample, up to ``NEAR_CELLS`` (255 beyond). A point ``d`` metres from a sample is at most
    ``ceil(d / CELL_M)`` cells from it, so a point whose cell is farther than that for its largest
    tolerance cannot be on a line: the KD-tree is asked only about the others (same answers)."""
    ij = grid.cell_ij(pts)
    occ = np.zeros(grid.shape, dtype=bool)
    occ[ij[:, 1], ij[:, 0]] = True
    level = np.full(grid.shape, 255, dtype=np.uint8)
    level[occ] = 0
    for k in range(1, NEAR_CELLS + 1):  # grow by one cell in each direction (3 x 3 square), separably
        grown = occ.copy()
        grown[1:] |= occ[:-1]
        grown[:-1] |= occ[1:]
        occ = grown.copy()
        occ[:, 1:] |= grown[:, :-1]
        occ[:, :-1] |= grown[:, 1:]
        level[occ & (level == 255)] = k
    return level.ravel()


def _may_be_within(level: np.ndarray, cells: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """False only where no line sample can lie within ``tol`` of the point in ``cells`` (True is "ask the
    tree")."""
    need = np.floor(tol / CELL_M + 1e-6) + 1  # >= ceil(tol / CELL_M), with a margin for rounding
    return (level[cells] <= need) | (need > NEAR_CELLS)


@dataclass
class _LineClasses:
    """All painted line classes in one KD-tree: a ground point takes the class of the nearest line
    sample when it lies within that class's half width (or half the pixel footprint)."""

    tree: cKDTree | None
    label: np.ndarray  # class code of each sample
    half_width: np.ndarray  # per class code
    points: np.ndarray | None = None  # the samples
    level: np.ndarray | None = None  # per cell of the map's grid, see _near_levels (set by on_grid)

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
        return cls(cKDTree(pts), np.concatenate(lab), half, pts)

    def on_grid(self, grid: _Grid) -> "_LineClasses":
        """These classes with the near-line raster of ``grid`` (what :meth:`classify`'s ``cells`` index)."""
        return replace(self, level=None if self.points is None else _near_levels(grid, self.points))

    def classify(self, xy: np.ndarray, footprint_half: np.ndarray, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(mask, code)``: points that lie on a painted line, and the line's class code (valid where
        ``mask``); ``cells`` are the points' cells in the map's grid."""
        if self.tree is None or len(xy) == 0:
            return np.zeros(len(xy), dtype=bool), np.zeros(len(xy), dtype=np.uint8)
        tol_max = np.sqrt(np.maximum(self.half_width.max(), footprint_half) ** 2 + (SAMPLE_SPACING_M / 2.0) ** 2)
        bound = float(np.max(tol_max))
        ask = np.flatnonzero(_may_be_within(self.level, cells, tol_max))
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


OUTSIDE, INSIDE, NEAR_EDGE = 0, 1, 2  # a polygon raster's cell states


def _edge_cells(geom, grid: _Grid) -> np.ndarray | None:
    """Flat indices of the cells of ``grid`` that an edge of the polygon(s) ``geom`` passes through or
    within ``EDGE_MARGIN_M`` of (None when ``geom`` holds anything but polygons)."""
    parts = shapely.get_parts(geom)
    if not all(shapely.get_type_id(parts) == shapely.GeometryType.POLYGON):
        return None
    segs = [np.stack([c[:-1], c[1:]], axis=1) for c in map(shapely.get_coordinates, shapely.get_rings(parts))
            if len(c) >= 2]
    if not segs:
        return np.zeros(0, np.intp)
    seg = np.concatenate(segs)
    a, b = seg[:, 0], seg[:, 1]
    # pieces of at most half a cell: the margin-grown box of each then spans at most 2 x 2 cells
    k = np.maximum(np.ceil(np.hypot(*(b - a).T) / (0.5 * CELL_M)).astype(np.int64), 1)
    of = np.repeat(np.arange(len(seg)), k)
    j = np.arange(int(k.sum())) - np.repeat(np.cumsum(k) - k, k)
    p0 = a[of] + (b[of] - a[of]) * (j / k[of])[:, None]
    p1 = a[of] + (b[of] - a[of]) * ((j + 1) / k[of])[:, None]
    lo = grid.cell_ij(np.minimum(p0, p1) - EDGE_MARGIN_M)
    hi = grid.cell_ij(np.maximum(p0, p1) + EDGE_MARGIN_M)
    cols = grid.shape[1]
    return np.concatenate([r * cols + c for c in (lo[:, 0], hi[:, 0]) for r in (lo[:, 1], hi[:, 1])])


def _polygon_raster(geom, grid: _Grid) -> np.ndarray | None:
    """Per cell of ``grid`` (flat): ``INSIDE`` or ``OUTSIDE`` where the whole cell is, ``NEAR_EDGE``
    where an edge comes near it. The cells of a row between two near-edge cells are all on one side of
    every edge, so GEOS is asked once per such run, at its first cell's centre."""
    edges = _edge_cells(geom, grid)
    if edges is None:
        return None
    rows, cols = grid.shape
    state = np.zeros(rows * cols, dtype=np.uint8)
    state[edges] = NEAR_EDGE
    free = (state != NEAR_EDGE).reshape(rows, cols)
    starts = free.copy()
    starts[:, 1:] &= ~free[:, :-1]  # a run starts after a near-edge cell or at the start of a row
    ends = free.copy()
    ends[:, :-1] &= ~free[:, 1:]
    first, last = np.flatnonzero(starts), np.flatnonzero(ends)
    if len(first):
        x = grid.origin[0] + (first % cols + 0.5) * CELL_M
        y = grid.origin[1] + (first // cols + 0.5) * CELL_M
        run_state = shapely.contains_xy(geom, x, y).astype(np.uint8)  # INSIDE = 1, OUTSIDE = 0
        state[free.ravel()] = np.repeat(run_state, last - first + 1)
    return state


@dataclass
class _Polys:
    """A union of polygons, prepared for fast point-in-polygon tests; with ``state`` (a
    :func:`_polygon_raster`), points in cells away from every edge are answered from their cell."""

    geom: object
    state: np.ndarray | None = None

    @classmethod
    def of(cls, polys: list) -> "_Polys":
        """The union of ``polys``, without a raster (see :meth:`with_raster`)."""
        polys = [p for p in polys if p is not None and not p.is_empty]
        g = shapely.union_all(polys) if polys else Polygon()
        shapely.prepare(g)
        return cls(g)

    def with_raster(self, grid: _Grid) -> "_Polys":
        return _Polys(self.geom, None if self.geom.is_empty else _polygon_raster(self.geom, grid))

    def contains(self, xy: np.ndarray, cells: np.ndarray | None = None) -> np.ndarray:
        """Whether each point is inside; ``cells``: the points' cells in the grid the raster was built on."""
        if self.geom.is_empty or len(xy) == 0:
            return np.zeros(len(xy), dtype=bool)
        if self.state is None or cells is None:  # GEOS for the points inside the bounding box only
            x0, y0, x1, y1 = shapely.bounds(self.geom)
            out = np.zeros(len(xy), dtype=bool)
            box = np.flatnonzero((xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1))
            if len(box):
                out[box] = shapely.contains_xy(self.geom, xy[box, 0], xy[box, 1])
            return out
        state = self.state[cells]
        out = state == INSIDE
        ask = np.flatnonzero(state == NEAR_EDGE)
        if len(ask):
            out[ask] = shapely.contains_xy(self.geom, xy[ask, 0], xy[ask, 1])
        return out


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
    grid: _Grid  # the cells of the drivable, walkway and near-line rasters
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
    lines = _LineClasses.of([(LABEL_BORDER, BORDER_WIDTH_M, borders), (LABEL_CURB, CURB_WIDTH_M, curbs),
                             (LABEL_DASHED, MARKING_WIDTH_M, dashes), (LABEL_SOLID, MARKING_WIDTH_M, solid)])
    drivable_p, walk_p = _Polys.of(drivable), _Polys.of(walk)
    grid = _grid_around([drivable_p.geom, walk_p.geom], lines.points)
    return MapLayers(
        drivable=drivable_p.with_raster(grid), walkway=walk_p.with_raster(grid), lines=lines.on_grid(grid), grid=grid,
        crosswalks=crosswalks, dashed_full=dashed_full, solid_lines=solid,
    )


def _grid_around(geoms: list, points: np.ndarray | None) -> _Grid:
    """The grid that covers ``geoms`` and ``points``."""
    boxes = [shapely.bounds(g) for g in geoms if not g.is_empty]
    if points is not None and len(points):
        boxes.append(np.r_[points.min(axis=0), points.max(axis=0)])
    b = np.array(boxes) if boxes else np.zeros((1, 4))
    return _Grid.around(b[:, :2].min(axis=0), b[:, 2:].max(axis=0))


_CACHE: "weakref.WeakKeyDictionary[RoadMap, MapLayers]" = weakref.WeakKeyDictionary()


def map_layers(rmap: RoadMap) -> MapLayers:
    """The render layers of ``rmap`` (built on first use, then cached while the map lives)."""
    layers = _CACHE.get(rmap)
    if layers is None:
        layers = _CACHE[rmap] = _build(rmap)
    return layers
