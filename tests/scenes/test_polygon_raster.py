"""The renderer's polygon rasters (layers._polygon_raster) answer point-in-polygon tests exactly as GEOS's
``contains_xy`` does, also for points on and a hair off the edges, inside holes and outside the map."""

import numpy as np
import shapely

from geovla_core.scenes.layers import CELL_M, INSIDE, NEAR_EDGE, _Grid, _Polys, _polygon_raster


def _polys(rng: np.random.Generator):
    """A union of random polygons (rectangles, buffered zig-zags), with a hole."""
    parts = [shapely.box(*(lambda x, y: (x, y, x + rng.uniform(2, 40), y + rng.uniform(2, 40)))(*rng.uniform(0, 120, 2)))
             for _ in range(6)]
    parts.append(shapely.buffer(shapely.LineString(np.cumsum(rng.normal(size=(20, 2)) * 6, axis=0) + 60), 3.0))
    g = shapely.union_all(parts)
    return shapely.difference(g, shapely.Point(*rng.uniform(20, 100, 2)).buffer(4.0))


def _probe_points(geom, rng: np.random.Generator) -> np.ndarray:
    coords = shapely.get_coordinates(shapely.get_rings(shapely.get_parts(geom)))
    mids = 0.5 * (coords[:-1] + coords[1:])
    offsets = [0.0, 1e-12, -1e-12, 1e-9, -1e-7, 3e-6, -2e-6]  # on, a hair off and just beyond EDGE_MARGIN_M
    tiny = rng.choice(offsets, size=(len(coords), 2))
    lo, hi = shapely.bounds(geom)[:2], shapely.bounds(geom)[2:]
    return np.concatenate([coords, mids, mids + tiny[1:], coords + tiny,
                           rng.uniform(lo - 20, hi + 20, (20000, 2)),  # also beyond the grid
                           np.floor(rng.uniform(lo, hi, (2000, 2)) / CELL_M) * CELL_M])  # cell corners


def test_raster_answers_like_geos():
    rng = np.random.default_rng(5)
    for _ in range(4):
        p = _Polys.of([_polys(rng)])
        lo, hi = shapely.bounds(p.geom)[:2], shapely.bounds(p.geom)[2:]
        grid = _Grid.around(lo - rng.uniform(0, 3), hi + rng.uniform(0, 3))
        fast = p.with_raster(grid)
        assert fast.state is not None and (fast.state == INSIDE).any() and (fast.state == NEAR_EDGE).any()
        xy = _probe_points(p.geom, rng)
        want = shapely.contains_xy(p.geom, xy[:, 0], xy[:, 1])
        np.testing.assert_array_equal(fast.contains(xy, grid.cells(xy)), want)
        np.testing.assert_array_equal(p.contains(xy), want)  # the bounding-box path (no raster)


def test_a_cell_crossed_by_an_edge_is_never_answered_from_the_raster():
    grid = _Grid.around(np.array([0.0, 0.0]), np.array([10.0, 10.0]))
    tri = shapely.Polygon([(0.3, 0.3), (9.7, 0.31), (5.0, 9.6)])
    state = _polygon_raster(tri, grid).reshape(grid.shape)
    xy = np.column_stack([np.linspace(0.3, 9.7, 5000), np.linspace(0.3, 0.31, 5000)])  # along the long edge
    assert (state.ravel()[grid.cells(xy)] == NEAR_EDGE).all()


def test_non_finite_points_are_outside_like_geos():
    p = _Polys.of([_polys(np.random.default_rng(7))])
    lo, hi = shapely.bounds(p.geom)[:2], shapely.bounds(p.geom)[2:]
    inside = shapely.get_coordinates(shapely.point_on_surface(p.geom))[0]
    for pad in (0.0, 0.5):  # an odd and an even number of columns (the old cast wrapped differently)
        grid = _Grid.around(lo, hi + pad)
        fast = p.with_raster(grid)
        bad = [np.nan, np.inf, -np.inf]
        xy = np.array([(a, b) for a in bad + [inside[0]] for b in bad + [inside[1]]][:-1])
        cells = grid.cells(xy)
        assert ((cells >= 0) & (cells < grid.shape[0] * grid.shape[1])).all()
        want = shapely.contains_xy(p.geom, xy[:, 0], xy[:, 1])
        assert not want.any()
        np.testing.assert_array_equal(fast.contains(xy, cells), want)
