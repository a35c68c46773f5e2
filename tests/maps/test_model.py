"""The RoadMap model: derived lane geometry, validation, spatial index, ego view, logged tracks."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import shapely

from geovla_core.errors import GeovlaError
from geovla_core.maps import (
    Crosswalk,
    Intersection,
    Lane,
    LaneBoundary,
    LineType,
    LoggedTrack,
    MapError,
    MapWarning,
    RoadBoundary,
    RoadMap,
)
from geovla_core.maps import synthetic as sy
from geovla_core.maps.geometry import from_ego, to_ego


def _lane(lid="a", y=0.0, length=10.0, width=2.0, **kw) -> Lane:
    x = np.linspace(0.0, length, 5)
    return Lane(lid, np.c_[x, np.full_like(x, y)], LaneBoundary(np.c_[x, np.full_like(x, y + width / 2)], "solid"),
                LaneBoundary(np.c_[x, np.full_like(x, y - width / 2)], LineType.DASHED), **kw)


def test_lane_derived_geometry():
    lane = _lane(length=40.0, width=3.0)
    assert lane.length == pytest.approx(40.0)
    assert lane.width == pytest.approx(3.0)
    assert lane.width_at(12.5) == pytest.approx(3.0)
    assert lane.polygon.area == pytest.approx(120.0)
    assert lane.left.line_type is LineType.SOLID and lane.right.line_type is LineType.DASHED
    np.testing.assert_allclose(lane.point_at(12.5), [12.5, 0.0])
    assert lane.project(np.array([7.0, 0.4])) == pytest.approx(7.0)
    np.testing.assert_allclose(lane.lateral_offset(np.array([[7.0, 0.4], [8.0, -1.1]])), [0.4, -1.1])


def test_width_varies_along_a_tapering_lane():
    c = np.array([[0.0, 0.0], [10.0, 0.0]])
    lane = Lane("t", c, LaneBoundary([[0, 1], [10, 2]]), LaneBoundary([[0, -1], [10, -2]]))
    assert lane.width_at(0.0) == pytest.approx(2.0)
    assert lane.width_at(5.0) == pytest.approx(3.0 * np.cos(np.arctan(0.1)) + 0.0, rel=0.02)
    assert 2.0 < lane.width < 4.0


@pytest.mark.parametrize("points", [[[0, 0]], [[0, 0, 0], [1, 1, 1]], [[0, 0], [np.nan, 1]], []])
def test_bad_polylines_are_rejected(points):
    with pytest.raises(ValueError):
        LaneBoundary(points)


def test_missing_reference_names_file_and_lane():
    a = _lane("a", successors=["ghost"])
    with pytest.raises(MapError, match=r"roads\.xml, lane a: successor 'ghost' does not exist"):
        RoadMap("m", "test", "roads.xml", [a])
    with pytest.raises(MapError, match="left neighbour 'x'"):
        RoadMap("m", "test", "roads.xml", [_lane("b", left_neighbor="x")])
    with pytest.raises(MapError, match="intersection J: lane 'zz'"):
        RoadMap("m", "test", "roads.xml", [_lane("c")], [Intersection("J", ("zz",))])
    assert issubclass(MapError, GeovlaError)


def test_duplicate_ids_are_errors():
    with pytest.raises(MapError, match="duplicate lane id"):
        RoadMap("m", "test", "f.xml", [_lane("a"), _lane("a", y=5.0)])


def test_self_intersecting_lane_is_repaired_with_warning_naming_it():
    bowtie = Lane("bow", [[0, 0], [10, 0]], LaneBoundary([[0, 1], [10, -1]]), LaneBoundary([[0, -1], [10, 1]]))
    with pytest.warns(MapWarning, match=r"f\.xml, lane bow: self-intersecting"):
        m = RoadMap("m", "test", "f.xml", [bowtie])
    assert m.lanes["bow"].polygon.is_valid
    assert m.lanes["bow"].polygon.area == pytest.approx(10.0)  # two triangles of 5 m^2


def test_empty_lane_polygon_is_an_error():
    flat = Lane("flat", [[0, 0], [10, 0]], LaneBoundary([[0, 0], [10, 0]]), LaneBoundary([[0, 0], [10, 0]]))
    with pytest.raises(MapError, match="lane flat: empty lane polygon"):
        RoadMap("m", "test", "f.xml", [flat])


def test_spatial_index_and_drivable_area():
    m = sy.straight_road(3, length=100.0, width=3.5)
    assert m.lanes_at((50.0, 1.0)) == ["L2"]
    assert m.lanes_at((50.0, 3.5)) == ["L1", "L2"]  # on the shared line
    assert m.lanes_at((50.0, 30.0)) == []
    assert m.nearest_lane((50.0, 30.0)) == "L0"
    assert set(m.lanes_near((50.0, 12.0), 2.0)) == {"L0"}
    pi, li = m.lanes_at_points(np.array([[10.0, 1.0], [10.0, 9.0], [10.0, 50.0]]))
    assert sorted(zip(pi.tolist(), [m.lane_ids[i] for i in li])) == [(0, "L2"), (1, "L0")]
    assert m.drivable_area.area == pytest.approx(100.0 * 10.5)
    assert m.extent == pytest.approx((0.0, 0.0, 100.0, 10.5))
    assert m.total_lane_length == pytest.approx(300.0)
    edges = {b.id: b.line_type for b in m.road_edges}
    assert edges == {"L0:left": LineType.SOLID, "L2:right": LineType.SOLID}


def test_intersection_polygon_defaults_to_member_union_and_flags_members():
    m = sy.junction()
    inter = m.intersections["J"]
    assert inter.polygon.area == pytest.approx(shapely.union_all([m.lanes[i].polygon for i in inter.lane_ids]).area)
    assert all(m.lanes[i].in_intersection for i in inter.lane_ids)
    assert not m.lanes["in0"].in_intersection


def test_ego_frame_round_trip():
    pose = (10.0, -3.0, 0.7)
    pts = np.random.default_rng(0).normal(size=(20, 2)) * 30
    np.testing.assert_allclose(from_ego(to_ego(pts, pose), pose), pts, atol=1e-9)
    np.testing.assert_allclose(to_ego(np.array([[10.0 + np.cos(0.7), -3.0 + np.sin(0.7)]]), pose), [[1.0, 0.0]], atol=1e-12)


def test_view_crops_and_moves_into_ego_frame():
    m = sy.straight_road(2, length=200.0, width=4.0)
    # ego at x=100 on the right lane (L1, y=2) facing +x
    v = m.view((100.0, 2.0, 0.0), 30.0)
    assert set(v.lanes) == {"L0", "L1"}
    c = v.lanes["L1"].centerline
    np.testing.assert_allclose(c[0], [-30.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(c[-1], [30.0, 0.0], atol=1e-6)
    assert v.lanes["L1"].attributes["s_offset"] == pytest.approx(70.0)
    # L0's centre line is 4 m to the left: it is cut where the disc leaves its polygon
    assert v.lanes["L0"].centerline[:, 1] == pytest.approx(4.0)
    assert v.lanes["L0"].left_neighbor is None and v.lanes["L1"].left_neighbor == "L0"
    assert v.metadata["view_of"] == m.name
    # facing -y (heading -pi/2): the road (+x) runs to the ego's left
    v2 = m.view((100.0, 2.0, -np.pi / 2), 10.0)
    d = v2.lanes["L1"].centerline[-1] - v2.lanes["L1"].centerline[0]
    assert d[1] > 0 and abs(d[0]) < 1e-6


def test_view_drops_links_outside_and_crops_boundaries_and_crosswalks():
    a = _lane("a", length=100.0, successors=["b"])
    x = np.linspace(100.0, 200.0, 5)
    b = Lane("b", np.c_[x, 0 * x], LaneBoundary(np.c_[x, 0 * x + 1]), LaneBoundary(np.c_[x, 0 * x - 1]), predecessors=["a"])
    cw = Crosswalk("cw", shapely.box(40, -1, 44, 1))
    rb = RoadBoundary("rb", [[0, -3], [200, -3]])
    m = RoadMap("m", "test", None, [a, b], crosswalks=[cw], boundaries=[rb])
    v = m.view((50.0, 0.0, 0.0), 20.0)
    assert set(v.lanes) == {"a"} and v.lanes["a"].successors == []
    assert set(v.crosswalks) == {"cw"}
    assert v.crosswalks["cw"].polygon.bounds == pytest.approx((-10.0, -1.0, -6.0, 1.0))
    assert v.boundaries["rb"].linestring.length == pytest.approx(2 * np.sqrt(20**2 - 9), rel=1e-3)
    with pytest.raises(ValueError):
        m.view((0, 0, 0), 0.0)


def test_logged_track_validation_and_interpolation():
    t = LoggedTrack(7, "Car", 4.5, 1.8, 0.1, [0.0, 0.1, 0.2], [[0, 0], [1, 0], [2, 0]], [3.1, -3.1, -3.0], [10, 12, 14])
    assert t.id == "7" and t.obstacle_type == "car"
    xy, h, v = t.state_at(0.05)
    np.testing.assert_allclose(xy, [0.5, 0.0])
    assert abs(abs(h) - np.pi) < 0.05  # no jump through zero between 3.1 and -3.1
    assert v == pytest.approx(11.0)
    assert t.state_at(0.3) is None
    np.testing.assert_allclose(t.vel[0], 10 * np.array([np.cos(3.1), np.sin(3.1)]))
    with pytest.raises(ValueError, match="strictly increasing"):
        LoggedTrack(1, "car", 4, 2, 0.1, [0.0, 0.0], [[0, 0], [1, 0]], [0, 0], [1, 1])
    with pytest.raises(ValueError, match="lengths differ"):
        LoggedTrack(1, "car", 4, 2, 0.1, [0.0, 0.1], [[0, 0], [1, 0]], [0], [1, 1])
    with pytest.raises(ValueError, match="positive"):
        LoggedTrack(1, "car", 0, 2, 0.1, [0.0], [[0, 0]], [0], [1])


def test_no_warning_for_a_clean_map():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sy.junction()
        sy.straight_road(4, opposite_lanes=2)
        sy.arc_road(30.0, np.pi / 2, n_lanes=3)
