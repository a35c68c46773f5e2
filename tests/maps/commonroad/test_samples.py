"""Facts read by hand from the bundled CommonRoad files."""

from __future__ import annotations

import numpy as np
import pytest
from geovla_core.maps.formats.commonroad import CommonRoadSource, read_roadmap, read_tracks

from geovla_core.maps import (
    LineType,
    count_arms,
    ego_lane,
    lane_position,
    merges_and_splits_ahead,
    next_intersection,
)


def test_us101_lane_counts_and_markings(samples):
    m = read_roadmap(samples["USA_US101-4_1_T-1"])
    assert m.source_format == "commonroad-2020a" and len(m.lanes) == 12
    # first section: lanelets 2 | 42 | 6 | 9 | 12 (left to right, adjacentRight/Left drivingDir="same")
    first = lane_position(m, "6")
    assert first.lane_ids_left_to_right == ("2", "42", "6", "9", "12")
    assert (first.lane_count, first.index_from_left, first.index_from_right) == (5, 3, 3)
    # second section: 4 | 40 | 7 | 10 | 13 | 16 (the slip road 15 joins as lane 16)
    second = lane_position(m, "16")
    assert second.lane_ids_left_to_right == ("4", "40", "7", "10", "13", "16")
    assert m.lanes["15"].successors == ["16"] and lane_position(m, "15").lane_count == 1
    # lanelet 2: <leftBound> broad_solid, <rightBound> dashed; lanelet 12: dashed / solid
    assert (m.lanes["2"].left.line_type, m.lanes["2"].right.line_type) == (LineType.SOLID, LineType.DASHED)
    assert (m.lanes["12"].left.line_type, m.lanes["12"].right.line_type) == (LineType.DASHED, LineType.SOLID)
    assert m.lanes["2"].successors == ["4"] and m.lanes["2"].lane_type == "urban"
    # first left-bound point of lanelet 2 in the file
    np.testing.assert_allclose(m.lanes["2"].left.points[0], [-40.54872163, 40.24680481])
    # an ego in the middle of lanelet 6, heading along it
    lane = m.lanes["6"]
    pose = (*lane.point_at(40.0), float(lane.heading_at(40.0)))
    assert ego_lane(m, pose).lane_id == "6"


def test_us101_track_states_equal_the_xml(samples):
    tracks = read_tracks(samples["USA_US101-4_1_T-1"])
    assert len(tracks) == 22
    t = next(t for t in tracks if t.id == "373")
    assert (t.obstacle_type, t.length, t.width, t.dt) == ("car", 4.7244, 2.1031, 0.1)
    np.testing.assert_allclose(t.xy[:2], [[20.8465, -38.8751], [22.0989, -39.973]])
    np.testing.assert_allclose(t.heading[:2], [-0.74444, -0.74647])
    np.testing.assert_allclose(t.speed[:2], [16.322, 16.4744])
    np.testing.assert_allclose(t.times[:3], [0.0, 0.1, 0.2])
    assert t.attributes["uncertain"] is False


def test_peach_intersection(samples):
    m = read_roadmap(samples["USA_Peach-4_8_T-1"])
    assert len(m.lanes) == 79 and list(m.intersections) == ["43922"]
    inter = m.intersections["43922"]
    # <incoming id="43923">: incomingLanelet 43402, 43404, 43406; ... four incomings
    assert inter.incoming[0] == ("43402", "43404", "43406")
    assert len(inter.incoming) == 4 and count_arms(m, "43922") == 4
    # successorsLeft of incoming 43925 (incoming 43349) is 43590; successorsRight of 43923 is 43646
    assert m.lanes["43590"].attributes["turn"] == "left" and m.lanes["43646"].attributes["turn"] == "right"
    assert {"43590", "43646", "43836"} <= set(inter.lane_ids)
    assert all(m.lanes[i].in_intersection for i in inter.lane_ids)
    # lanelet 43349: adjacentLeft drivingDir="opposite" ref 43341, adjacentRight same 43208
    l = m.lanes["43349"]
    assert (l.left_neighbor, l.left_same_direction, l.right_neighbor, l.right_same_direction) == ("43341", False, "43208", True)
    # its trafficSignRef 43839 is R2-1 (max speed) with additionalValue 15.6464 m/s
    assert l.speed_limit == pytest.approx(15.6464)
    assert l.attributes["traffic_lights"] == ["43920"] and "stop_line" in l.attributes
    j = next_intersection(m, "43349", 0.0)
    assert j.kind == "four-way" and j.entry_lane == "43590"
    assert j.distance == pytest.approx(l.length)


def test_peach_track(samples):
    t = next(t for t in read_tracks(samples["USA_Peach-4_8_T-1"]) if t.id == "507")
    np.testing.assert_allclose(t.xy[:3], [[-8.1864, 14.4662], [-8.6807, 14.1046], [-9.1267, 13.7735]])
    np.testing.assert_allclose(t.heading[:2], [-2.7699, -2.5031])
    assert t.speed[0] == pytest.approx(6.9799)


def test_anglet_four_way(samples):
    m = read_roadmap(samples["FRA_Anglet-1_1_T-1"])
    assert len(m.lanes) == 20 and count_arms(m, "88248") == 4
    # <incoming id="88244">: incomingLanelet 85603 -> successorsRight 86787, Straight 86788, Left 86786
    assert {m.lanes[i].attributes["turn"] for i in ("86787", "86788", "86786")} == {"right", "straight", "left"}
    assert m.lanes["85604"].speed_limit == pytest.approx(13.88888888888889)  # sign 86064, id 274
    assert len(read_tracks(samples["FRA_Anglet-1_1_T-1"])) == 8


def test_a9_2018b_lanelets_and_obstacles(samples):
    m = read_roadmap(samples["DEU_A9-3_1_T-1"])
    assert m.source_format == "commonroad-2018b" and len(m.lanes) == 32
    assert m.lanes["436"].speed_limit == pytest.approx(27.78)  # <speedLimit>27.78</speedLimit>
    assert m.lanes["436"].successors == ["444", "446"]  # a split
    assert lane_position(m, "436").lane_ids_left_to_right == ("442", "440", "438", "436")
    ev = merges_and_splits_ahead(m, "436", 0.0, distance=1000.0)  # lanelet 436 is 668 m long
    assert ev[0].kind == "split" and ev[0].lane_id == "436"
    assert ev[0].distance == pytest.approx(m.lanes["436"].length)
    tracks = read_tracks(samples["DEU_A9-3_1_T-1"])
    assert len(tracks) == 9 and all(t.dt == 0.2 for t in tracks)
    t = next(t for t in tracks if t.id == "3536")
    # <obstacle id="3536"><role>dynamic</role>, rectangle 3.0024 x 1.7945, uncertain positions
    assert (t.obstacle_type, t.length, t.width) == ("car", 3.0024, 1.7945)
    np.testing.assert_allclose(t.xy[:2], [[351.6643758281, -5866.331045464546], [357.0545917691177, -5866.296812159101]])
    assert t.heading[0] == pytest.approx((0.0011 + 0.0347) / 2)
    assert t.speed[0] == pytest.approx((27.0104 + 27.4908) / 2)
    np.testing.assert_allclose(t.times[:2], [0.0, 0.2])
    assert t.attributes["uncertain"] is True


def test_zam_tutorial_and_source_object(samples):
    src = CommonRoadSource()
    p = samples["ZAM_Tutorial-1_1_T-1"]
    assert src.can_load(p) and src.suffixes == (".xml",)
    m = src.load(p)
    assert len(m.lanes) == 3 and len(src.load_tracks(p)) == 1
    assert m.total_lane_length == pytest.approx(597.0, abs=0.5)


@pytest.mark.parametrize("name", ["USA_US101-4_1_T-1", "DEU_A9-3_1_T-1", "USA_Peach-4_8_T-1"])
def test_logged_vehicles_drive_in_lanes_and_the_ego_view_agrees(samples, name):
    m, tracks = read_roadmap(samples[name]), read_tracks(samples[name])
    states = [(float(x), float(y), float(h)) for t in tracks for (x, y), h in zip(t.xy, t.heading)]
    matched = [ego_lane(m, p) for p in states]
    assert sum(bool(x and x.inside) for x in matched) >= 0.95 * len(states)
    pose, match = next((p, x) for p, x in zip(states, matched) if x is not None)
    view = m.view(pose, 40.0)
    in_view = ego_lane(view, (0.0, 0.0, 0.0))
    assert in_view.lane_id == match.lane_id
    assert in_view.lateral_offset == pytest.approx(match.lateral_offset, abs=1e-6)
    assert in_view.s + view.lanes[match.lane_id].attributes["s_offset"] == pytest.approx(match.s, abs=1e-6)
