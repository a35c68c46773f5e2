"""Facts read by hand from the esmini sample maps, checked against what the reader builds."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from geovla_core.maps import sample_map
from geovla_core.maps.formats.opendrive import OpenDriveSource, read_opendrive
from geovla_core.maps.formats.opendrive._xml import Ctx
from geovla_core.maps.formats.opendrive.roads import read_road
from lxml import etree

from geovla_core.maps import LineType, RoadMap
from geovla_core.maps.junctions import (
    count_arms,
    junction_kind,
    merges_and_splits_ahead,
    next_intersection,
)
from geovla_core.maps.shape import road_shape_ahead

DATA = sample_map("e6mini.xodr").parent  # the OpenDRIVE samples bundled with geovla-core
FILES = sorted(DATA.glob("*.xodr"))

_CACHE: dict[str, RoadMap] = {}


def load(name: str) -> RoadMap:
    if name not in _CACHE:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # the sample files are clean: any repair warning is a bug
            _CACHE[name] = read_opendrive(DATA / name)
    return _CACHE[name]


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_every_sample_loads_cleanly(path: Path) -> None:
    m = load(path.name)
    assert m.source_format == "opendrive" and m.lanes
    for lane in m.lanes.values():
        assert lane.polygon.area > 0
        # centerline and both bounds run the same way: start points are closer than end-to-start
        assert np.linalg.norm(lane.left.points[0] - lane.centerline[0]) < np.linalg.norm(lane.left.points[-1] - lane.centerline[0])
        assert np.linalg.norm(lane.right.points[0] - lane.centerline[0]) < np.linalg.norm(lane.right.points[-1] - lane.centerline[0])
        # the left bound really is on the driver's left
        assert lane.lateral_offset(lane.left.points[len(lane.left.points) // 2]) > 0
        assert lane.lateral_offset(lane.right.points[len(lane.right.points) // 2]) < 0


def test_lane_counts_by_hand() -> None:
    # curve_road_mixed: 3 roads x (1 left + 1 right) driving lanes
    assert len(load("curve_road_mixed.xodr").lanes) == 6
    # simple_4way: 4 arms and 6 connecting roads, each with lanes 1 and -1
    assert len(load("simple_4way_intersection.xodr").lanes) == 20
    # highway example: 53 <lane type="driving"> elements, all of positive width
    assert sum(ln.drivable for ln in load("highway_example_with_merge_and_split.xodr").lanes.values()) == 53
    # e6mini: lanes 2,3,4 and -2,-3,-4 are driving, 5 and -5 hard shoulders ("stop"), the rest borders
    m = load("e6mini.xodr")
    assert sorted(k for k, ln in m.lanes.items() if ln.drivable) == sorted(f"0:0:{i}" for i in (2, 3, 4, -2, -3, -4))
    assert {m.lanes["0:0:5"].lane_type, m.lanes["0:0:-5"].lane_type} == {"stop"} and not m.lanes["0:0:5"].drivable
    # fabriksgatan: 20 driving lanes, 12 sidewalks kept as non-drivable lanes
    f = load("fabriksgatan.xodr")
    assert sum(ln.drivable for ln in f.lanes.values()) == 20
    assert sum(ln.lane_type == "sidewalk" and not ln.drivable for ln in f.lanes.values()) == 12


def test_simple_4way_junction_is_four_way() -> None:
    m = load("simple_4way_intersection.xodr")
    assert list(m.intersections) == ["1"]
    inter = m.intersections["1"]
    assert inter.attributes["incoming_roads"] == ("0", "1", "2", "3")
    assert len(inter.lane_ids) == 12 and all(m.lanes[i].in_intersection for i in inter.lane_ids)
    assert junction_kind(count_arms(m, "1")) == "four-way"
    # approaching on road 0's right lane (drives +s towards the junction at s=100)
    info = next_intersection(m, "0:0:-1", 10.0)
    assert info is not None and info.kind == "four-way" and info.distance == pytest.approx(90.0, abs=0.5)
    # the roads carry <type><speed max="10" unit="m/s"/>
    assert m.lanes["0:0:-1"].speed_limit == pytest.approx(10.0)


def _vertex_curvature(points: np.ndarray) -> np.ndarray:
    """Turning angle between consecutive segments over their mean length (exact vertices on a circle
    give 1/R up to O(step^2/R^2))."""
    d = np.diff(points, axis=0)
    h = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    seg = np.linalg.norm(d, axis=1)
    return np.diff(h) / (0.5 * (seg[1:] + seg[:-1]))


def test_curve_road_arc_curvature_is_one_over_radius() -> None:
    path = DATA / "curve_road_mixed.xodr"
    root = etree.parse(str(path)).getroot()
    arcs = {r.get("id"): float(r.find("planView/geometry/arc").get("curvature")) for r in root.iter("road")}
    assert arcs == {"0": 0.005, "1": -0.005, "2": 0.005}  # read by hand: radius 200 m
    ctx = Ctx(path)
    for road_el in root.iter("road"):
        road = read_road(road_el, ctx)
        s = np.linspace(1.0, road.ref.length - 1.0, 25)
        np.testing.assert_allclose(road.ref.curvature(s), arcs[road.id], rtol=1e-6)
    # the driving path 0:-1 -> 1:+1 (road 1 is driven against its s) -> 2:-1 is one left curve whose
    # right-lane centerline (1.5 m outside the reference line) has radius 201.5 m
    m = load("curve_road_mixed.xodr")
    assert m.lanes["0:0:-1"].successors == ["1:0:1"] and m.lanes["1:0:1"].successors == ["2:0:-1"]
    for lid in ("0:0:-1", "1:0:1", "2:0:-1"):
        np.testing.assert_allclose(_vertex_curvature(m.lanes[lid].centerline), 1.0 / 201.5, rtol=1e-4)
    shape = road_shape_ahead(m, "0:0:-1", 0.0, distance=150.0)
    assert shape.kind == "curve_left" and shape.turn_radius == pytest.approx(201.5, rel=5e-3)
    # arc length of the outer lane: 100 m of reference line at radius 201.5 instead of 200
    assert m.lanes["0:0:-1"].length == pytest.approx(100.0 * 201.5 / 200.0, rel=1e-4)


def test_highway_split_and_merge() -> None:
    m = load("highway_example_with_merge_and_split.xodr")
    # road 0: lane -4 opens from zero width at s=50 next to lane -3 -> lane -3 splits in two
    assert sorted(m.lanes["0:0:-3"].successors) == ["0:1:-3", "0:1:-4"]
    # road 1: left lane 3 (driven against s) narrows to zero width at s=10 into lane 2 -> merge
    assert sorted(m.lanes["1:0:2"].predecessors) == ["1:1:2", "1:1:3"]
    events = merges_and_splits_ahead(m, "0:0:-3", 0.0, 100.0)
    assert [(e.kind, e.lane_id) for e in events][:1] == [("split", "0:0:-3")]
    assert {e.kind for e in merges_and_splits_ahead(m, "1:1:2", 10.0, 100.0)} == {"merge"}
    # two junctions: the exit (road 0 -> connecting roads 3 and 4) and the entry (-> road 1)
    assert sorted(m.intersections) == ["1", "2"]
    assert m.intersections["1"].attributes["incoming_roads"] == ("0", "1")


def test_road_marks_to_line_types() -> None:
    e6 = load("e6mini.xodr")
    # right side drives +s: lane -2's inner border is border lane -1's solid mark, its outer its broken one
    assert (e6.lanes["0:0:-2"].left.line_type, e6.lanes["0:0:-2"].right.line_type) == (LineType.SOLID, LineType.DASHED)
    assert (e6.lanes["0:0:-3"].left.line_type, e6.lanes["0:0:-3"].right.line_type) == (LineType.DASHED, LineType.DASHED)
    assert (e6.lanes["0:0:-4"].left.line_type, e6.lanes["0:0:-4"].right.line_type) == (LineType.DASHED, LineType.SOLID)
    # left side drives against s: the driver's left is the inner border again
    assert (e6.lanes["0:0:2"].left.line_type, e6.lanes["0:0:2"].right.line_type) == (LineType.SOLID, LineType.DASHED)
    four = load("simple_4way_intersection.xodr")
    assert four.lanes["0:0:-1"].left.line_type is LineType.DASHED  # centre lane mark "broken"
    assert four.lanes["100:0:-1"].left.line_type is LineType.SOLID  # connecting roads: "solid"
    # fabriksgatan road 0: driving lane 1 (no mark), border strip 2, sidewalk 3 -> the driver's right is a curb
    fab = load("fabriksgatan.xodr")
    assert fab.lanes["0:0:1"].right.line_type is LineType.CURB and fab.lanes["0:0:1"].left.line_type is LineType.DASHED


def test_neighbours_and_directions() -> None:
    e6 = load("e6mini.xodr")
    lane = e6.lanes["0:0:-3"]
    assert (lane.left_neighbor, lane.left_same_direction, lane.right_neighbor) == ("0:0:-2", True, "0:0:-4")
    assert e6.lanes["0:0:-2"].left_neighbor is None  # a border lane separates the carriageways
    assert e6.lanes["0:0:-4"].right_neighbor is None  # the shoulder is not a driving neighbour
    curve = load("curve_road_mixed.xodr")
    assert (curve.lanes["0:0:-1"].left_neighbor, curve.lanes["0:0:-1"].left_same_direction) == ("0:0:1", False)
    assert (curve.lanes["1:0:1"].left_neighbor, curve.lanes["1:0:1"].left_same_direction) == ("1:0:-1", False)


def test_agrees_with_pyxodr() -> None:
    """Independent oracle: pyxodr's lane centre lines lie within 1 cm of ours on every sample."""
    pytest.importorskip("pyxodr")
    import shapely
    from pyxodr.road_objects.network import RoadNetwork

    for path in FILES:
        ours = load(path.name)
        net = RoadNetwork(str(path), resolution=0.1)
        checked = 0
        for road in net.get_roads():
            for sec in road.lane_sections:
                for lane in sec.lanes:
                    key = f"{road.id}:{sec.lane_section_ordinal}:{lane.id}"
                    if key not in ours.lanes:
                        continue
                    pts = lane.centre_line[:, :2]
                    inner = (pts[len(pts) // 20 : len(pts) - len(pts) // 20] if len(pts) > 20 else pts)[::20]
                    assert shapely.distance(shapely.points(inner), ours.lanes[key].linestring).max() < 0.01, key
                    checked += 1
        assert checked == sum(1 for k in ours.lanes), path.name


def test_registered_and_found_by_suffix() -> None:
    from geovla_core.maps import load_map
    from geovla_core.plugins import get_registry

    src = get_registry("map_source").get("opendrive")
    assert isinstance(src, OpenDriveSource) and src.can_load(DATA / "e6mini.xodr")
    assert not src.can_load(Path(__file__))
    m = load_map(DATA / "curve_road_mixed.xodr")
    assert m.source_format == "opendrive" and len(m.lanes) == 6
