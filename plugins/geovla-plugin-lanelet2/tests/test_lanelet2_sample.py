"""Facts read by hand from mapping_example.osm (Karlsruhe, FZI), checked against the reader's map."""

from __future__ import annotations

import warnings
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import shapely
from geovla_plugin_lanelet2 import Lanelet2Source

from geovla_core.maps import LineType, MapWarning, RoadMap

DATA = Path(__file__).resolve().parents[1] / "geovla_plugin_lanelet2" / "data"  # the package data
OSM = DATA / "mapping_example.osm"


@pytest.fixture(scope="module")
def sample() -> RoadMap:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        m = Lanelet2Source().load(OSM)
    # the only repair: lanelet 45566's outline crosses itself (its bounds touch), and it says so
    msgs = [str(w.message) for w in caught if issubclass(w.category, MapWarning)]
    assert msgs == [f"{OSM}, lane 45566: self-intersecting lane outline repaired"]
    return m


def test_counts(sample: RoadMap) -> None:
    # 371 lanelets: 8 crosswalks (subtype=crosswalk) + 337 road + 8 highway + 14 bicycle + 2 walkway + 2 rail
    assert len(sample.crosswalks) == 8
    assert sample.metadata["lanelets"] == 371 and len(sample.areas) == 76
    by_type = Counter(lane.lane_type for lane in sample.lanes.values() if not lane.attributes["inverted"])
    assert by_type == {"road": 337, "highway": 8, "bicycle_lane": 14, "walkway": 2, "rail": 2}
    # 17 road lanelets carry participant:bicycle/pedestrian=yes (shared paths: not for cars);
    # 60 road lanelets have one_way=no and get a second, inverted lane
    drivable = [lane for lane in sample.lanes.values() if lane.drivable]
    assert len(drivable) == 337 - 17 + 8 + 60
    assert sum(lane.id.endswith(":inv") for lane in sample.lanes.values()) == 60


def test_boundary_types(sample: RoadMap) -> None:
    types = Counter(t for lane in sample.lanes.values() if lane.drivable for t in (lane.left.line_type, lane.right.line_type))
    for lt in (LineType.CURB, LineType.DASHED, LineType.SOLID, LineType.ROAD_BORDER, LineType.VIRTUAL):
        assert types[lt] > 0, lt
    # lanelet 45098: left bound way 43610 is line_thin/dashed, right bound way 43526 curbstone
    lane = sample.lanes["45098"]
    assert (lane.left.line_type, lane.right.line_type) == (LineType.DASHED, LineType.CURB)
    # lanelet 45566: left line_thin/solid, right curbstone/low
    assert (sample.lanes["45566"].left.line_type, sample.lanes["45566"].right.line_type) == (LineType.SOLID, LineType.CURB)
    # road boundaries: the curbstones, road borders, walls, fences and guard rails of the file
    kinds = Counter(b.line_type for b in sample.boundaries.values())
    assert kinds[LineType.CURB] == 138 + 112 + 75 and kinds[LineType.ROAD_BORDER] == 238 + 36 + 11 + 4


def test_speed_limits(sample: RoadMap) -> None:
    urban = {lane.speed_limit for lane in sample.lanes.values() if lane.drivable and lane.lane_type == "road"}
    # German urban default (location=urban); the one speed_limit relation (45390, sign de274_1) is
    # referenced by no lanelet, so it limits nothing
    assert len(urban) == 1 and urban.pop() == pytest.approx(50 / 3.6)
    highway = [lane for lane in sample.lanes.values() if lane.lane_type == "highway"]
    assert all(lane.speed_limit is None and lane.attributes["advisory_speed"] == pytest.approx(130 / 3.6) for lane in highway)


def test_lane_graph_is_consistent(sample: RoadMap) -> None:
    lanes = sample.lanes
    n_succ = 0
    for lid, lane in lanes.items():
        for s in lane.successors:
            assert lid in lanes[s].predecessors
            assert np.linalg.norm(lanes[s].centerline[0] - lane.centerline[-1]) < 1.0
            n_succ += 1
        for side, other in (("left", "right"), ("right", "left")):
            nb = getattr(lane, f"{side}_neighbor")
            if nb is not None and getattr(lane, f"{side}_same_direction"):
                assert getattr(lanes[nb], f"{other}_neighbor") == lid
    assert n_succ > 300
    # bidirectional lanelet 43672: two lanes over the same area, driven opposite ways
    a, b = lanes["43672"], lanes["43672:inv"]
    assert np.allclose(a.centerline[::-1], b.centerline, atol=1e-6)
    assert a.polygon.symmetric_difference(b.polygon).area < 1e-6 * a.polygon.area
    assert sum(1 for lane in lanes.values() if lane.left_neighbor and not lane.left_same_direction) > 0


def test_intersections(sample: RoadMap) -> None:
    assert len(sample.intersections) == 5
    for inter in sample.intersections.values():
        members = [sample.lanes[i] for i in inter.lane_ids]
        assert all(m.in_intersection and m.drivable for m in members)
        assert len(inter.incoming) >= 2  # paths from at least two approaches cross here
        lines = [m.linestring for m in members]
        crossing = any(
            not shapely.intersection(a, b).is_empty and shapely.intersection(a, b).distance(shapely.MultiPoint([a.coords[0], a.coords[-1], b.coords[0], b.coords[-1]])) > 1.0
            for i, a in enumerate(lines) for b in lines[i + 1:]
        )  # fmt: skip
        assert crossing and inter.polygon.area > 0


def test_projection_origin(sample: RoadMap) -> None:
    default = sample
    assert (default.metadata["origin_lat"], default.metadata["origin_lon"]) == (49.00345654351, 8.42427590707)  # first node
    assert max(abs(v) for v in default.extent) < 3000  # metres around the first node
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        shifted = Lanelet2Source(origin=(49.0, 8.4)).load(OSM)
    d = shifted.lanes["45098"].centerline[0] - default.lanes["45098"].centerline[0]
    # the first node lies 0.0034565 deg north and 0.0242759 deg east of (49, 8.4)
    east, north = 0.02427590707 * 111_320 * np.cos(np.radians(49.0017)), 0.00345654351 * 111_132
    assert np.hypot(*d) == pytest.approx(np.hypot(east, north), rel=0.005)


def test_registered() -> None:
    from geovla_core.maps import find_map_source
    from geovla_core.plugins import get_registry

    src = get_registry("map_source").get("lanelet2")
    assert isinstance(src, Lanelet2Source) and src.can_load(OSM) and not src.can_load(Path(__file__))
    assert find_map_source(OSM)[0] == "lanelet2"  # loading through load_map: see test_lanelet2_unseen
