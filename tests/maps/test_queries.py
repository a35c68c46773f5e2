"""Geometry queries on hand-built maps whose answers follow from how they were built."""

from __future__ import annotations

import numpy as np
import pytest

from geovla_core.maps import (
    LineType,
    allowed_manoeuvres,
    boundary_distances,
    boundary_line_types,
    ego_context,
    ego_lane,
    lane_position,
    merges_and_splits_ahead,
    next_intersection,
    polyline_shape,
    road_shape_ahead,
)
from geovla_core.maps import synthetic as sy


@pytest.fixture(scope="module")
def road3():
    # 3 lanes eastbound (L0 leftmost .. L2 rightmost, 3.5 m each, right edge at y=0), 2 westbound on the left
    return sy.straight_road(3, length=200.0, width=3.5, opposite_lanes=2)


@pytest.mark.parametrize("y, lane, from_left, from_right", [(1.0, "L2", 3, 1), (5.2, "L1", 2, 2), (9.0, "L0", 1, 3)])
def test_straight_three_lane_road(road3, y, lane, from_left, from_right):
    m = ego_lane(road3, (80.0, y, 0.05))
    assert m.lane_id == lane and m.inside
    assert m.s == pytest.approx(80.0)
    pos = lane_position(road3, m.lane_id)
    assert pos.lane_count == 3
    assert (pos.index_from_left, pos.index_from_right) == (from_left, from_right)
    assert pos.lane_ids_left_to_right == ("L0", "L1", "L2")


def test_opposite_direction_is_its_own_carriageway(road3):
    m = ego_lane(road3, (80.0, 12.25, np.pi))
    assert m.lane_id == "O0"
    assert lane_position(road3, "O0").lane_count == 2
    # heading east in a westbound lane: not matched to it
    assert ego_lane(road3, (80.0, 12.25, 0.0)).lane_id != "O0"
    assert ego_lane(road3, (80.0, 40.0, 0.0)) is None


def test_line_types_and_distances(road3):
    assert boundary_line_types(road3, "L0") == (LineType.SOLID, LineType.DASHED)
    assert boundary_line_types(road3, "L1") == (LineType.DASHED, LineType.DASHED)
    assert boundary_line_types(road3, "L2") == (LineType.DASHED, LineType.SOLID)
    d = boundary_distances(road3, (80.0, 5.0, 0.0))
    assert d.to_left_lane_boundary == pytest.approx(2.0)
    assert d.to_right_lane_boundary == pytest.approx(1.5)
    assert d.to_right_road_edge == pytest.approx(5.0)
    assert d.to_left_road_edge == pytest.approx(17.5 - 5.0)  # beyond the two oncoming lanes
    assert d.lane_width == pytest.approx(3.5)


def test_lane_changes_follow_neighbours_and_lines(road3):
    mid = allowed_manoeuvres(road3, "L1", 50.0)
    assert mid.lane_change_left and mid.lane_change_right and mid.straight
    assert not (mid.left_turn or mid.right_turn)
    left = allowed_manoeuvres(road3, "L0", 50.0)
    assert not left.lane_change_left  # solid centre line, oncoming traffic beyond
    assert left.lane_change_right
    assert not allowed_manoeuvres(road3, "L2", 50.0).lane_change_right


@pytest.mark.parametrize("radius", [25.0, 50.0, 200.0])
@pytest.mark.parametrize("sign", [1, -1])
def test_arc_curvature_is_one_over_radius(radius, sign):
    m = sy.arc_road(radius, sign * np.pi / 2)
    shape = road_shape_ahead(m, "A", 0.0, 30.0)
    assert shape.kind == ("curve_left" if sign > 0 else "curve_right")
    assert shape.mean_curvature == pytest.approx(sign / radius, rel=1e-3)
    assert shape.max_curvature == pytest.approx(sign / radius, rel=1e-3)
    assert shape.turn_radius == pytest.approx(radius, rel=1e-3)
    assert shape.heading_change == pytest.approx(sign * 30.0 / radius, rel=1e-3)
    assert shape.distance == pytest.approx(30.0)


def test_shape_ahead_crosses_lanes_and_straight_is_straight():
    m = sy.arc_road(40.0, np.pi / 2, lead_in=30.0)
    assert road_shape_ahead(m, "S", 0.0, 25.0).kind == "straight"
    shape = road_shape_ahead(m, "S", 10.0, 40.0)  # 20 m straight, then 20 m of the arc
    assert shape.lane_ids == ("S", "A")
    assert shape.heading_change == pytest.approx(20.0 / 40.0, rel=5e-3)
    assert shape.max_curvature == pytest.approx(1 / 40.0, rel=1e-2)
    line = np.c_[np.linspace(0, 100, 11), np.zeros(11)]
    s = polyline_shape(line)
    assert (s.kind, s.heading_change, s.turn_radius) == ("straight", 0.0, float("inf"))


def test_four_way_junction():
    m = sy.junction(radius=10.0, arm_length=60.0)
    j = next_intersection(m, "in0", 20.0)
    assert (j.kind, j.arms, j.junction_id) == ("four-way", 4, "J")
    assert j.distance == pytest.approx(40.0)
    man = allowed_manoeuvres(m, "in0", 20.0)
    assert man.straight and man.left_turn and man.right_turn and not man.u_turn
    # arm 0 points east, so in0 drives west: north (arm 1) is a right turn, south (arm 3) a left turn
    assert man.junction_lanes == {"right": ("c0_1",), "straight": ("c0_2",), "left": ("c0_3",)}
    assert man.junction_distance == pytest.approx(40.0)
    inside = next_intersection(m, "c0_2", 1.0)
    assert inside.inside and inside.distance == 0.0


def test_t_junction():
    m = sy.junction((0.0, np.pi, -np.pi / 2))  # east, west, south
    assert next_intersection(m, "in0", 0.0).kind == "three-way"
    from_south = allowed_manoeuvres(m, "in2", 0.0)
    assert (from_south.straight, from_south.left_turn, from_south.right_turn) == (False, True, True)
    from_east = allowed_manoeuvres(m, "in0", 0.0)
    assert (from_east.straight, from_east.left_turn, from_east.right_turn) == (True, True, False)
    # a junction beyond the look-ahead is not reported
    assert next_intersection(m, "in0", 0.0, max_distance=30.0) is None


def test_five_arms_is_other():
    m = sy.junction(tuple(np.linspace(0, 2 * np.pi, 6)[:-1]), radius=15.0)
    assert next_intersection(m, "in0", 0.0).kind == "other"


def test_split_and_merge_ahead():
    sp = sy.split_road(length=100.0)
    ev = merges_and_splits_ahead(sp, "A", 30.0)
    assert [(e.kind, e.lane_id, e.other_lane_ids) for e in ev] == [("split", "A", ("C",))]
    assert ev[0].distance == pytest.approx(70.0)
    assert merges_and_splits_ahead(sp, "A", 30.0, distance=50.0) == []
    mg = sy.merge_road(length=100.0)
    ev = merges_and_splits_ahead(mg, "A", 10.0)
    assert [(e.kind, e.lane_id, e.other_lane_ids) for e in ev] == [("merge", "M", ("R",))]
    assert ev[0].distance == pytest.approx(90.0)
    # junction fan-out is not a split unless asked for
    j = sy.junction()
    assert merges_and_splits_ahead(j, "in0", 0.0) == []
    assert {e.kind for e in merges_and_splits_ahead(j, "in0", 0.0, include_junctions=True)} == {"split", "merge"}


def test_ego_context_bundles_everything(road3):
    ctx = ego_context(road3, (20.0, 5.0, 0.0))
    assert ctx.lane_id == "L1" and ctx.position.lane_count == 3
    assert ctx.left_line is LineType.DASHED and ctx.shape.kind == "straight"
    assert ctx.junction is None and ctx.events == ()
    assert set(ctx.manoeuvres.names()) == {"straight", "lane_change_left", "lane_change_right"}
    off = ego_context(road3, (20.0, 80.0, 0.0))
    assert off.match is None and off.position is None


@pytest.mark.filterwarnings("ignore::geovla_core.maps.MapWarning")  # the hairpin connector c2_1 is repaired
def test_shallow_ramp_stays_its_own_arm():
    # arms west and 17 degrees off west: close and nearly parallel, but the map's incoming groups
    # say they are different roads (a motorway merge), so the junction has three arms
    m = sy.junction((0.0, np.pi, np.pi - 0.3), radius=10.0)
    assert next_intersection(m, "in0", 0.0).arms == 3
