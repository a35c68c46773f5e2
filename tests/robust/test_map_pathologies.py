"""Issue 18 items 12-16: unreadable and UTF-16 map files say what is wrong; a map cannot ask for unbounded
work (lane length budget, self-overlapping arcs); empty maps are one error for every reader; absurd
coordinates are refused naming the bound; swapped lanelet bounds are detected, fixed and named."""

from __future__ import annotations

import builtins
import os
import warnings

import numpy as np
import pytest

from geovla_core.errors import MapError
from geovla_core.maps import MapWarning, load_map, sample_map
from geovla_core.maps import loading

XODR_ROAD = """<road id="{rid}" junction="-1" length="{length}">
  <planView><geometry s="0" x="{x}" y="{y}" hdg="0" length="{length}">{geom}</geometry></planView>
  <lanes><laneSection s="{s}"><center><lane id="0" type="none"/></center>
   <right><lane id="-1" type="driving"><width sOffset="0" a="3.5" b="0" c="0" d="0"/></lane></right>
  </laneSection></lanes></road>"""


def xodr(tmp_path, roads, name="m.xodr"):
    p = tmp_path / name
    p.write_text(f"<OpenDRIVE><header/>{''.join(roads)}</OpenDRIVE>")
    return p


def road(rid="1", length=30.0, x=0.0, y=0.0, geom="<line/>", s=0.0):
    return XODR_ROAD.format(rid=rid, length=length, x=x, y=y, geom=geom, s=s)


def cr_file(tmp_path, lanelets, name="cr.xml"):
    def pts(points):
        return "".join(f"<point><x>{x!r}</x><y>{y!r}</y></point>" for x, y in points)

    body = "".join(f'<lanelet id="{i}"><leftBound>{pts(left)}</leftBound><rightBound>{pts(right)}</rightBound>'
                   f"<laneletType>urban</laneletType></lanelet>" for i, (left, right) in enumerate(lanelets, 1))
    p = tmp_path / name
    p.write_text(f'<?xml version="1.0" ?>\n<commonRoad benchmarkID="T-1_1_T-1" commonRoadVersion="2020a" '
                 f'timeStepSize="0.1">{body}</commonRoad>\n')
    return p


# -- item 12 ---------------------------------------------------------------------------------------
def test_unreadable_file_says_permission_denied(tmp_path, monkeypatch):
    p = xodr(tmp_path, [road()])
    if os.geteuid() != 0:
        p.chmod(0)
    else:  # root reads anything: make the open fail as it would for another user
        real = builtins.open

        def deny(file, *a, **k):
            if str(file) == str(p):
                raise PermissionError(13, "Permission denied", str(p))
            return real(file, *a, **k)

        monkeypatch.setattr(loading, "open", deny, raising=False)
    with pytest.raises(MapError, match=r"m\.xodr: cannot read the map file \(permission denied\)"):
        load_map(p)


@pytest.mark.parametrize("encoding, shown", [("utf-16", "UTF-16"), ("utf-16-le", "UTF-16LE"), ("utf-16-be", "UTF-16BE")])
def test_utf16_file_names_its_encoding(tmp_path, encoding, shown):
    p = tmp_path / "u.xodr"
    p.write_bytes(sample_map("simple_4way_intersection.xodr").read_text().encode(encoding))
    with pytest.raises(MapError, match=rf"u\.xodr: the map file is {shown} text; geovla reads map files in UTF-8"):
        load_map(p)


def test_directory_and_empty_file(tmp_path):
    with pytest.raises(MapError, match="is a directory, not a map file"):
        load_map(tmp_path)
    (tmp_path / "e.xml").write_text("")
    with pytest.raises(MapError, match="the map file is empty"):
        load_map(tmp_path / "e.xml")


# -- item 13 ---------------------------------------------------------------------------------------
def _never(what):
    def fail(*args, **kwargs):
        raise AssertionError(f"{what} was reached: the map should have been refused before it")
    return fail


def test_huge_opendrive_roads_are_refused_before_sampling(tmp_path, monkeypatch):
    from geovla_core.maps.formats.opendrive import build as odr_build

    p = xodr(tmp_path, [road(str(i), 99999.0, y=10.0 * i) for i in range(50)])
    # "before sampling" is checked by structure, not by a wall-clock bound (flaky on a busy machine)
    monkeypatch.setattr(odr_build, "sample_section", _never("lane sampling"))
    with pytest.raises(MapError, match=r"asks for 5000 km of lanes \(50 roads\), more than the \d+ km allowed "
                                       r"for a \d+\.\d KB file; set GEOVLA_MAP_MAX_LANE_KM"):
        load_map(p)


def test_long_self_overlapping_arc_is_refused_fast(tmp_path, monkeypatch):
    p = xodr(tmp_path, [road(length=99999.0, geom='<arc curvature="0.0001"/>')])
    with pytest.raises(MapError, match="asks for 100 km of lanes"):
        load_map(p)
    monkeypatch.setenv("GEOVLA_MAP_MAX_LANE_KM", "200")  # raised: now the winding check answers, quickly
    from geovla_core.maps import model

    # quickly = before the lane outline is built and repaired (make_valid took minutes on this arc)
    monkeypatch.setattr(model.shapely, "make_valid", _never("outline repair (make_valid)"))
    with pytest.raises(MapError, match=r"lane 1:0:-1: turns through 573 degrees over \d+ m, more than a full circle"):
        load_map(p)


def test_raised_limit_lets_a_long_straight_road_load(tmp_path, monkeypatch):
    p = xodr(tmp_path, [road(length=60000.0)])
    with pytest.raises(MapError, match="asks for 60 km"):
        load_map(p)
    monkeypatch.setenv("GEOVLA_MAP_MAX_LANE_KM", "61")
    assert load_map(p).lanes["1:0:-1"].length == pytest.approx(60000.0)


# -- item 14 ---------------------------------------------------------------------------------------
def test_lane_section_beyond_the_road_warns_and_an_empty_map_is_an_error(tmp_path):
    p = xodr(tmp_path, [road(s=100.0)])
    with pytest.warns(MapWarning, match=r"road 1, laneSection 0: starts at or beyond the road's end"):
        with pytest.raises(MapError, match="the map has no lanes"):
            load_map(p)


@pytest.mark.requires_plugins("lanelet2")  # the .osm case
def test_empty_maps_are_one_error_in_every_format(tmp_path):
    osm = tmp_path / "e.osm"
    osm.write_text("<?xml version='1.0'?><osm version='0.6'><node id='1' lat='49.0' lon='8.4'/></osm>")
    cr = cr_file(tmp_path, [])
    for p in (osm, cr):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with pytest.raises(MapError, match="no lanes|no <lanelet>"):
                load_map(p)


# -- item 15 ---------------------------------------------------------------------------------------
def test_absurd_coordinates_are_refused_in_every_reader(tmp_path):
    big = 1e300
    with pytest.raises(MapError, match=r"coordinate of 1e\+300 m, beyond the \+-1e\+08 m"):
        load_map(xodr(tmp_path, [road(x=big)]))
    with pytest.raises(MapError, match=r"lanelet 1.*1e\+300|1e\+300.*lanelet 1"):
        load_map(cr_file(tmp_path, [([(0, 3.5), (big, 3.5)], [(0, 0), (big, 0)])]))
    osm = tmp_path / "big.osm"
    nodes = "".join(f"<node id='{i}' lat='{lat}' lon='{lon}'/>" for i, (lat, lon) in
                    enumerate([(49.0, 8.4), (1e300, 8.4), (49.0, 8.40001), (49.00003, 8.40001)], 1))
    osm.write_text("<?xml version='1.0'?><osm version='0.6'>" + nodes +
                   "<way id='10'><nd ref='1'/><nd ref='2'/></way><way id='11'><nd ref='3'/><nd ref='4'/></way>"
                   "<relation id='20'><member type='way' role='left' ref='10'/><member type='way' role='right' "
                   "ref='11'/><tag k='type' v='lanelet'/><tag k='subtype' v='road'/></relation></osm>")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(MapError):
            load_map(osm)


# -- item 16 ---------------------------------------------------------------------------------------
def test_swapped_commonroad_bounds_are_fixed_and_named(tmp_path):
    good = ([(0, 3.5), (50, 3.5)], [(0, 0), (50, 0)])  # left bound at y = 3.5, left of +x
    swapped = ([(0, 10.5), (50, 10.5)], [(0, 14.0), (50, 14.0)])  # "left" bound is on the right
    p = cr_file(tmp_path, [good, swapped])
    with pytest.warns(MapWarning, match=r"cr\.xml, lane 2: left and right bounds are swapped"):
        rmap = load_map(p)
    lane = rmap.lanes["2"]
    assert np.allclose(lane.left.points[:, 1], 14.0) and np.allclose(lane.right.points[:, 1], 10.5)
    assert lane.lateral_offset(lane.left.points[0]) > 0 > lane.lateral_offset(lane.right.points[0])
    assert rmap.lanes["1"].left.points[0, 1] == 3.5  # the good lanelet is untouched
