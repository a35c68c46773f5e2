"""The vertex rectangles that spare point-in-polygon tests never reject a point a polygon contains."""

from __future__ import annotations

import numpy as np
import shapely

from geovla_core.scoring.drivable import DrivableMap, _inside_rectangles, ego_areas_of_maps
from geovla_core.scoring.ego_box import ego_coords
from geovla_core.scoring.scene import MapPolygon


def _diagonal_map(origin=(664_000.0, 3_997_000.0)):
    """UTM-sized coordinates: a road at 37 degrees, a lane on it, a curved connector and a holed car park."""
    ox, oy = origin
    a = np.deg2rad(37.0)
    u, v = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
    road = np.array([ox, oy]) + np.array([[0, -4], [120, -4], [120, 4], [0, 4]]) @ np.stack([u, v])
    lane = np.array([ox, oy]) + np.array([[0, -4], [120, -4], [120, 0], [0, 0]]) @ np.stack([u, v])
    t = np.linspace(0, np.pi / 2, 40)
    arc = np.array([ox + 60, oy]) + np.column_stack([30 * np.cos(t), 30 * np.sin(t)])
    inner = np.array([ox + 60, oy]) + np.column_stack([26 * np.cos(t[::-1]), 26 * np.sin(t[::-1])])
    park = np.array([[ox - 40, oy - 40], [ox - 10, oy - 40], [ox - 10, oy - 10], [ox - 40, oy - 10]])
    hole = np.array([[ox - 30, oy - 30], [ox - 20, oy - 30], [ox - 20, oy - 20], [ox - 30, oy - 20]])
    polys = (MapPolygon("rb", "ROADBLOCK", road), MapPolygon("l0", "LANE", lane),
             MapPolygon("c0", "LANE_CONNECTOR", np.concatenate([arc, inner])),
             MapPolygon("cp", "CARPARK_AREA", park, (hole,)))
    return DrivableMap.build(polys, origin, ("l0",))


def test_no_point_inside_a_polygon_is_rejected():
    m = _diagonal_map()
    rng = np.random.default_rng(0)
    verts = shapely.get_coordinates(m.geometries)
    lo, hi = verts.min(axis=0) - 5, verts.max(axis=0) + 5
    pts = np.concatenate([rng.uniform(lo, hi, (20_000, 2)), verts,  # anywhere, and exactly on the vertices
                          (verts[:-1] + verts[1:]) / 2])  # and on (or next to) the edges
    for g in range(len(m.geometries)):
        inside = shapely.contains_xy(m.geometries[g], pts[:, 0], pts[:, 1])
        out = ~_inside_rectangles(pts[None, :, 0], pts[None, :, 1], m.rectangles[g][None])[0]
        assert not (inside & out).any()
        assert out.mean() > 0.3  # and they do spare tests (the diagonal road's bounds are far larger)


def test_ego_areas_equal_the_exhaustive_test():
    m = _diagonal_map()
    rng = np.random.default_rng(1)
    verts = shapely.get_coordinates(m.geometries)
    states = np.zeros((8, 41, 3))
    states[..., :2] = rng.uniform(verts.min(axis=0), verts.max(axis=0), (8, 41, 2))
    states[..., 2] = rng.uniform(-np.pi, np.pi, (8, 41))
    coords = ego_coords(states)
    coords.reshape(-1, 5, 2)[::7, 0] = verts[rng.integers(0, len(verts), len(coords.reshape(-1, 5, 2)[::7]))]
    areas, in_inter = ego_areas_of_maps([m], [coords], [states[..., :2]])
    expected, _ = m.ego_areas(coords)  # every point against every polygon
    assert np.array_equal(areas[0], expected)
