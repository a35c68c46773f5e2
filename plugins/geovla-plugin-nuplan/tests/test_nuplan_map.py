"""The nuPlan GeoPackage map source: maps written by GDAL (pyogrio), the reference maps, bad files."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from geovla_core.errors import MapError
from geovla_core.maps import (
    LineType,
    allowed_manoeuvres,
    boundary_distances,
    ego_context,
    ego_lane,
    lane_position,
    load_map,
    next_intersection,
    road_shape_ahead,
    shortest_route,
)

import pyogrio  # noqa: E402,F401  the independent writer (this plugin's test extra; scripts/install.sh installs it)
import nuplan_writer as writer  # noqa: E402

DATA = Path(__file__).resolve().parent / "data"
OX, OY = writer.ORIGIN


@pytest.fixture(scope="module")
def gpkg(tmp_path_factory) -> Path:
    return writer.write_gpkg(tmp_path_factory.mktemp("nuplan") / "test-town" / "map.gpkg")


@pytest.fixture(scope="module")
def rmap(gpkg):
    return load_map(gpkg)


def test_gdal_written_map_loads_with_its_schema(rmap, gpkg) -> None:
    assert rmap.source_format == "nuplan" and rmap.name == "test-town"
    assert sorted(rmap.lanes) == sorted(["11", "12", "21", "31", "32", "71", "2001", "2002", "2003"])
    l11, l12 = rmap.lanes["11"], rmap.lanes["12"]
    # lane graph: exit_lane_fid -> connector -> entry_lane_fid
    assert l11.successors == ["2001"] and sorted(l12.successors) == ["2002", "2003"]
    assert rmap.lanes["2003"].predecessors == ["12"] and rmap.lanes["2003"].successors == ["71"]
    assert rmap.lanes["71"].predecessors == ["2003"]
    # lane index within its group, neighbours, the opposite lane found across the shared centre line
    assert (l11.attributes["lane_index"], l12.attributes["lane_index"]) == (0, 1)
    assert (l11.right_neighbor, l12.left_neighbor, l11.road_id, rmap.lanes["2001"].road_id) == ("12", "11", "1", "1001")
    assert l11.left_neighbor == "21" and not l11.left_same_direction
    # speed limits (NULL -> None), boundary types, boundaries oriented along the baseline (502 is stored reversed)
    assert (l11.speed_limit, l12.speed_limit, rmap.lanes["2003"].speed_limit) == (13.41, None, 8.94)
    assert (l11.left.line_type, l11.right.line_type, l12.right.line_type) == (LineType.SOLID, LineType.DASHED, LineType.SOLID)
    np.testing.assert_allclose(l11.right.points[[0, -1]], [[OX, OY - 3.5], [OX + 100, OY - 3.5]])
    # coordinates stay in the map's projected CRS (UTM 19N metres)
    np.testing.assert_allclose(l11.centerline[[0, -1]], [[OX, OY - 1.75], [OX + 100, OY - 1.75]])
    assert l11.polygon.area == pytest.approx(350.0)
    inter = rmap.intersections["9000"]
    assert sorted(inter.lane_ids) == ["2001", "2002", "2003"] and inter.incoming == (("11", "12"),)
    assert all(rmap.lanes[i].in_intersection for i in inter.lane_ids)
    assert list(rmap.crosswalks) == ["6101"]
    kinds = sorted(a.area_type for a in rmap.areas.values())
    assert kinds == ["drivable", "parking", "stop_line", "walkway"]
    meta = rmap.metadata
    assert meta["crs"] == "EPSG:32619"
    assert sorted(meta["roadblocks"]) == ["1", "2", "3", "7"] and sorted(meta["roadblocks"]["1"]["lane_ids"]) == ["11", "12"]
    assert meta["roadblock_connectors"]["1002"] | {"polygon": None} == {"polygon": None, "lane_ids": ["2003"], "from": "1", "to": "7"}


def test_queries_checked_by_hand_at_two_places(rmap) -> None:
    # place 1: right-hand lane 11 of the eastbound road, 30 m along it, heading east
    pose = (OX + 30.0, OY - 1.75, 0.0)
    m = ego_lane(rmap, pose)
    assert m.lane_id == "11" and m.s == pytest.approx(30.0) and abs(m.lateral_offset) < 1e-9
    pos = lane_position(rmap, "11")
    assert (pos.lane_count, pos.index_from_left, pos.lane_ids_left_to_right) == (2, 1, ("11", "12"))
    d = boundary_distances(rmap, pose, m)
    # lane bounds at y 0 / -3.5; road edges: across the westbound lane to y 3.5, and y -7
    assert (d.to_left_lane_boundary, d.to_right_lane_boundary) == pytest.approx((1.75, 1.75))
    assert (d.to_left_road_edge, d.to_right_road_edge, d.lane_width) == pytest.approx((5.25, 5.25, 3.5))
    j = next_intersection(rmap, "11", 30.0)
    assert (j.junction_id, j.distance, j.arms, j.inside) == ("9000", pytest.approx(70.0), 3, False)
    man = allowed_manoeuvres(rmap, "11", 30.0)
    assert man.straight and man.lane_change_right and not man.lane_change_left  # solid centre line on the left
    assert road_shape_ahead(rmap, "11", 30.0).kind == "straight"
    assert ego_context(rmap, pose).speed_limit == 13.41
    # place 2: inside the right-turn connector 2003 from lane 12 towards the southbound lane 71
    c = rmap.lanes["2003"]
    p = c.point_at(c.length / 2)
    h = c.heading_at(c.length / 2)
    m2 = ego_lane(rmap, (p[0], p[1], h))
    assert m2.lane_id == "2003" and m2.inside
    assert -np.pi / 2 < h < 0  # turning from east to south
    j2 = next_intersection(rmap, "2003", c.length / 2)
    assert j2.inside and j2.junction_id == "9000"
    ctx = ego_context(rmap, (p[0], p[1], h))
    assert ctx.speed_limit == 8.94
    route = shortest_route(rmap, "12", "71")
    assert list(route.lane_ids) == ["12", "2003", "71"]


def test_layers_stored_in_another_crs_are_reprojected(tmp_path, rmap) -> None:
    """Geometry stored as lon/lat (EPSG:4326) while meta names EPSG:32619: brought into UTM as nuPlan's to_crs."""
    other = load_map(writer.write_gpkg(tmp_path / "ll" / "map.gpkg", store_epsg=4326))
    for lid, lane in rmap.lanes.items():
        np.testing.assert_allclose(other.lanes[lid].centerline, lane.centerline, atol=1e-3)
    assert other.crosswalks["6101"].polygon.equals_exact(rmap.crosswalks["6101"].polygon, 1e-3)


@pytest.mark.parametrize("kwargs, message", [
    ({"drop": ("boundaries",)}, "missing layer 'boundaries'"),
    ({"meta_crs": None}, "no 'projectedCoordSystem' row"),
    ({"meta_crs": "EPSG:4326"}, "is not a projected CRS"),
    ({"meta_crs": "EPSG:999999"}, "is not a known CRS"),
    ({"store_epsg": None}, "undefined CRS"),
])
def test_bad_geopackages_get_clear_errors(tmp_path, kwargs, message) -> None:
    path = writer.write_gpkg(tmp_path / "bad" / "map.gpkg", **kwargs)
    with pytest.raises(MapError, match=message) as err:
        load_map(path)
    assert str(path) in str(err.value)


def test_truncated_and_foreign_files(tmp_path, gpkg) -> None:
    cut = tmp_path / "cut.gpkg"
    cut.write_bytes(gpkg.read_bytes()[: gpkg.stat().st_size // 2])
    with pytest.raises(MapError, match="truncated GeoPackage"):
        load_map(cut)
    junk = tmp_path / "junk.gpkg"
    junk.write_bytes(b"SQLite format 3\x00" + b"\x00" * 200)
    with pytest.raises(MapError, match="not a"):
        load_map(junk)
    # the CLI prints one line naming the file, no traceback
    r = subprocess.run([sys.executable, "-m", "geovla_core", "map", "info", str(cut)], capture_output=True, text=True)
    assert r.returncode != 0 and "truncated GeoPackage" in r.stderr and "Traceback" not in r.stderr


def test_map_cli_info_and_plot(tmp_path, gpkg) -> None:
    r = subprocess.run([sys.executable, "-m", "geovla_core", "map", "info", str(gpkg)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "nuplan" in r.stdout and "9 (9 drivable, 3 in intersections)" in r.stdout
    out = tmp_path / "m.png"
    r = subprocess.run([sys.executable, "-m", "geovla_core", "map", "plot", str(gpkg), "-o", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert out.stat().st_size > 10_000


def test_every_static_geo_qa_generator_answers_on_it(rmap) -> None:
    from geovla_core.plugins import get_registry
    from geovla_core.qa import QAScene

    poses = [(OX + 30.0, OY - 1.75, 0.0), (OX + 60.0, OY - 5.25, 0.0), (OX + 95.0, OY - 5.25, 0.0),
             (OX + 50.0, OY + 1.75, np.pi), (OX + 150.0, OY - 1.75, 0.0)]
    rng = np.random.default_rng(0)
    answered = {}
    for entry in get_registry("qa_generator"):
        gen = entry.obj
        if getattr(gen, "kind", "static") != "static":
            continue
        for i, pose in enumerate(poses):
            scene = QAScene(token=f"t{i}", road_map=rmap, pose=pose, velocity=(8.0, 0.0))
            if gen.generate(scene, rng) is not None:
                answered[gen.category] = answered.get(gen.category, 0) + 1
    assert set(answered) == {"lane", "geometry", "intersection", "boundary", "topology"}


@pytest.mark.parametrize("name, lanes, connectors", [("navsim-raw", 4, 2), ("navsim-raw-b", 12, 14)])
def test_reference_maps(name, lanes, connectors) -> None:
    rmap = load_map(DATA / name / "maps" / "us-ma-boston" / "9.12.1817" / "map.gpkg")
    kinds = [lane.attributes["nuplan_layer"] for lane in rmap.lanes.values()]
    assert (kinds.count("lane"), kinds.count("lane_connector")) == (lanes, connectors)
    assert rmap.name == "us-ma-boston" and rmap.metadata["version"] == "9.12.1817"
    if name == "navsim-raw":
        assert rmap.lanes["20"].predecessors == ["10"] and rmap.lanes["20"].successors == ["30"]
        assert ego_lane(rmap, (331050.0, 4689000.0 - 1.75, 0.0)).lane_id == "10"
    else:
        assert rmap.lanes["81"].speed_limit is None and rmap.lanes["2003"].speed_limit == 8.94
        assert rmap.lanes["2003"].predecessors == ["11"] and rmap.lanes["2003"].successors == ["51"]
        assert len(rmap.intersections["6000"].incoming) == 4
        assert sorted(rmap.metadata["roadblock_connectors"]) == [str(i) for i in range(1001, 1013)]


def test_corrupt_geometry_and_dangling_intersection(tmp_path, gpkg) -> None:
    import shutil
    import sqlite3

    from geovla_core.maps import MapWarning

    bad = tmp_path / "wkb" / "map.gpkg"
    bad.parent.mkdir()
    shutil.copy(gpkg, bad)
    with sqlite3.connect(bad) as con:  # GDAL's R-tree triggers call SpatiaLite functions plain sqlite3 lacks
        for (name,) in con.execute("select name from sqlite_master where type = 'trigger'").fetchall():
            con.execute(f'drop trigger "{name}"')
        con.execute("update lanes_polygons set geom = ? where fid = 12", (b"GP\x00\x01\xe6\x7f\x00\x00" + b"\x01\x03junk",))
    with pytest.raises(MapError, match=r"layer 'lanes_polygons', fid 12: invalid WKB geometry"):
        load_map(bad)
    with sqlite3.connect(bad) as con:
        con.execute("update lanes_polygons set geom = ? where fid = 12", (b"not a gpkg blob",))
    with pytest.raises(MapError, match=r"fid 12: geometry is not a GeoPackage binary blob"):
        load_map(bad)
    # a connector naming an intersection the map lacks: kept, outside any intersection, with a warning
    layers = writer.map_layers()
    layers["intersections"] = [dict(layers["intersections"][0], fid=9001)]
    path = writer.write_gpkg(tmp_path / "dangling" / "map.gpkg", layers=layers)
    with pytest.warns(MapWarning, match="intersection_fid 9000 .* names no 'intersections' row"):
        rmap = load_map(path)
    assert not rmap.lanes["2001"].in_intersection and rmap.intersections["9001"].lane_ids == ()


def test_remaining_map_queries_view_and_camera(rmap) -> None:
    """The rest of geovla's map API on the nuPlan map: junction helpers, routing, lateral chains, the
    ego-frame crop and the synthetic front camera."""
    from geovla_core.maps import (count_arms, curvature_profile, junction_kind, junction_of, lateral_chain,
                                  merges_and_splits_ahead, path_ahead, route_from, straightest_successor, turn_of)
    from geovla_core.scenes.render import render_front

    assert junction_of(rmap, "2003") == "9000" and count_arms(rmap, "9000") == 3
    assert junction_kind(3) == "three-way"
    assert turn_of(rmap, "2003") == "right" and turn_of(rmap, "2001") == "straight"
    assert straightest_successor(rmap, "12") == "2002"
    assert merges_and_splits_ahead(rmap, "12", 50.0) == []  # 12 -> 2002 | 2003 fans out into the junction
    (split,) = merges_and_splits_ahead(rmap, "12", 50.0, include_junctions=True)
    assert (split.kind, split.distance, split.lane_id) == ("split", pytest.approx(50.0), "12")
    assert lateral_chain(rmap, "12", "left", same_direction_only=False) == [("11", "left"), ("21", "right")]
    path = path_ahead(rmap, "12", 50.0, 80.0, prefer=["2003"])
    assert list(path.lane_ids) == ["12", "2003", "71"]
    assert list(route_from(rmap, "11", 150.0).lane_ids) == ["11", "2001", "31"]
    assert np.allclose(curvature_profile(rmap.lanes["11"].centerline)[1], 0.0)
    local = rmap.view((OX + 95.0, OY - 5.25, 0.0), 15.0)  # lane 71 starts 22.5 m away
    assert {"12", "2002", "2003"} <= set(local.lanes) and "71" not in local.lanes
    np.testing.assert_allclose(local.lanes["12"].centerline[-1], [5.0, 0.0], atol=1e-6)  # ego frame
    img = render_front(rmap, np.array([OX + 30.0, OY - 1.75, 0.0]))
    assert img.shape == (64, 128, 3) and img.std() > 5  # road, markings and sky drawn
