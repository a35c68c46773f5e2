"""Routes over the lane graph."""

from __future__ import annotations

import numpy as np
import pytest

from geovla_core.maps import (
    MapError,
    path_ahead,
    route_from,
    shortest_route,
    straightest_successor,
)
from geovla_core.maps import synthetic as sy
from geovla_core.maps.geometry import arc_lengths


def test_path_ahead_follows_successors_and_stops_at_distance():
    m = sy.junction(radius=10.0, arm_length=60.0)
    r = path_ahead(m, "in0", 10.0, 30.0)
    assert r.lane_ids == ["in0"] and r.length == pytest.approx(30.0)
    r = path_ahead(m, "in0", 10.0, 100.0)
    assert r.lane_ids == ["in0", "c0_2", "out2"]  # straight on at the junction
    assert r.length == pytest.approx(100.0, abs=1e-6)
    assert path_ahead(m, "in0", 10.0, 500.0).length == pytest.approx(50.0 + 20.0 + 60.0)  # dead end
    assert r.lane_starts[1] == pytest.approx(50.0)
    assert r.lane_at(60.0) == "c0_2"
    assert path_ahead(m, "in0", 10.0, 150.0, prefer=["c0_3"]).lane_ids[1] == "c0_3"
    dead_end = path_ahead(m, "out2", 0.0, 500.0)
    assert dead_end.lane_ids == ["out2"] and dead_end.length == pytest.approx(60.0)


def test_route_from_with_turns():
    m = sy.junction()
    assert route_from(m, "in0", 200.0, turns=["left"]).lane_ids == ["in0", "c0_3", "out3"]
    assert route_from(m, "in0", 200.0, turns=["right"]).lane_ids == ["in0", "c0_1", "out1"]
    assert route_from(m, "in0", 200.0).lane_ids == ["in0", "c0_2", "out2"]
    assert straightest_successor(m, "in0") == "c0_2"
    with pytest.raises(ValueError):
        route_from(m, "in0", 200.0, turns=["sideways"])


def test_shortest_route_and_centerline():
    m = sy.junction(radius=10.0, arm_length=60.0)
    r = shortest_route(m, "in0", "out1")
    assert r.lane_ids == ["in0", "c0_1", "out1"] and r.transitions == ["successor", "successor"]
    expected = 60.0 + m.lanes["c0_1"].length + 60.0
    assert r.length == pytest.approx(expected)
    np.testing.assert_allclose(r.centerline[0], m.lanes["in0"].start)
    np.testing.assert_allclose(r.centerline[-1], m.lanes["out1"].end)
    assert np.all(np.diff(arc_lengths(r.centerline)) > 0)  # no repeated joint vertices
    with pytest.raises(MapError, match="not reachable"):
        shortest_route(m, "out1", "in0")
    with pytest.raises(MapError, match="no such lane"):
        shortest_route(m, "in0", "nowhere")


def test_lane_changes_in_routes():
    m = sy.straight_road(3, length=200.0)
    r = shortest_route(m, "L0", "L2")
    assert r.lane_ids == ["L0", "L1", "L2"]
    assert r.transitions == ["lane_change_right", "lane_change_right"]
    assert r.centerline[0][1] > r.centerline[-1][1]
    with pytest.raises(MapError):
        shortest_route(m, "L0", "L2", lane_changes=False)
