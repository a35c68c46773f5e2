"""A Lanelet2 map written here (never seen by the reader), broken OSM files, and fuzzing."""

from __future__ import annotations

import importlib.util
import os
import random
import re
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from geovla_plugin_lanelet2 import Lanelet2Source
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from geovla_core.errors import MapError
from geovla_core.maps import LineType, MapWarning, RoadMap, load_map
from geovla_core.maps.queries import (
    boundary_distances,
    boundary_line_types,
    ego_lane,
    lane_position,
)

_spec = importlib.util.spec_from_file_location("_l2_osm_builder", Path(__file__).with_name("_osm_builder.py"))
builder = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(builder)  # type: ignore[union-attr]

DATA = Path(__file__).resolve().parents[1] / "geovla_plugin_lanelet2" / "data"  # the package data


@pytest.fixture(scope="module")
def unseen(tmp_path_factory) -> tuple[RoadMap, dict[str, int]]:
    text, ids = builder.two_lane_road()
    path = tmp_path_factory.mktemp("l2") / "munich.osm"
    path.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return load_map(path), ids


def test_unseen_map(unseen) -> None:
    m, ids = unseen
    A, B, C, D = (str(ids[k]) for k in "ABCD")
    assert m.source_format == "lanelet2"
    assert sorted(m.lanes) == sorted([A, B, C, D]) and all(m.lanes[i].drivable for i in (A, B, C, D))
    # origin = first node = the start of the dashed middle line, (0, 0) in the builder's frame
    assert np.allclose(m.lanes[A].left.points[0], [0.0, 0.0], atol=0.05)
    assert m.lanes[A].length == pytest.approx(50.0, rel=2e-3)  # UTM scale error is < 0.1 % near a zone centre
    assert m.lanes[A].successors == [C] and m.lanes[B].successors == [D] and m.lanes[C].predecessors == [A]
    assert (m.lanes[A].left_neighbor, m.lanes[A].left_same_direction) == (B, True)
    assert m.lanes[B].right_neighbor == A and m.lanes[A].right_neighbor is None
    assert boundary_line_types(m, A) == (LineType.DASHED, LineType.CURB)
    assert boundary_line_types(m, B) == (LineType.SOLID, LineType.DASHED)
    assert boundary_line_types(m, C) == (LineType.VIRTUAL, LineType.ROAD_BORDER)
    assert len(m.crosswalks) == 1 and m.crosswalks[str(ids["crosswalk"])].polygon.area == pytest.approx(4 * 7, rel=0.01)
    assert [a.area_type for a in m.areas.values()] == ["parking"] and m.areas[str(ids["parking"])].polygon.area == pytest.approx(140, rel=0.01)
    assert m.lanes[A].speed_limit == pytest.approx(50 / 3.6)
    assert not m.intersections  # nothing crosses
    # queries on it: ego in lane A at x=25 heading east
    x0, y0 = m.lanes[A].left.points[0]
    match = ego_lane(m, (x0 + 25.0, y0 - 1.75, 0.0))
    assert match is not None and match.lane_id == A
    pos = lane_position(m, A)
    assert (pos.lane_count, pos.index_from_right, pos.index_from_left) == (2, 1, 2)
    dist = boundary_distances(m, (x0 + 25.0, y0 - 1.75, 0.0), match)
    assert dist is not None


def test_bidirectional_lanelet(tmp_path: Path) -> None:
    o = builder.Osm()
    left = o.way([(0, 3), (40, 3)], type="curbstone")
    right = o.way([(0, -3), (40, -3)], type="curbstone")
    lid = o.lanelet(left, right, one_way="no")
    p = tmp_path / "bidir.osm"
    p.write_text(o.text())
    m = Lanelet2Source().load(p)
    fwd, inv = m.lanes[str(lid)], m.lanes[f"{lid}:inv"]
    assert fwd.centerline[-1][0] > fwd.centerline[0][0] and inv.centerline[-1][0] < inv.centerline[0][0]
    assert ego_lane(m, (20.0 + fwd.centerline[0][0], fwd.centerline[0][1], np.pi)).lane_id == f"{lid}:inv"


# -- bad input -----------------------------------------------------------------------------------
def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.osm"
    p.write_text(text)
    return p


def test_truncated(tmp_path: Path) -> None:
    text = (DATA / "mapping_example.osm").read_text()
    with pytest.raises(MapError, match=r"bad\.osm: malformed XML \(line \d+\)"):
        Lanelet2Source().load(_write(tmp_path, text[: len(text) // 3]))


@pytest.mark.parametrize(
    "edit, pattern",
    [
        (lambda t: re.sub(r"<nd ref='(\d+)'/>", "<nd ref='999999'/>", t, count=1), r"way \d+ \(line \d+\): node 999999 does not exist"),
        (lambda t: t.replace("role='right'", "role='centre'", 1), r"lanelet \d+ \(line \d+\): needs exactly one 'right' bound way, has 0"),
        (lambda t: re.sub(r"ref='(\d+)' role='left'", "ref='424242' role='left'", t, count=1), r"relation \d+ .*member way 424242 does not exist"),
        (lambda t: re.sub(r"lat='[^']*'", "lat='91.5'", t, count=1), r"node \d+ \(line \d+\): lat/lon \(91.5, .*out of range"),
        (lambda t: re.sub(r"lon='[^']*'", "lon='east'", t, count=1), r"node \d+ \(line \d+\): bad or missing lat/lon"),
        (lambda t: t.replace("<osm ", "<map ").replace("</osm>", "</map>"), r"root element is <map>"),
        (lambda t: re.sub(r"<node [^>]*/>", "", t), r"no <node> elements"),
    ],
    ids=["missing-node", "missing-bound", "missing-way", "lat-range", "lon-text", "root", "no-nodes"],
)
def test_errors_name_file_and_element(tmp_path: Path, edit, pattern: str) -> None:
    text, _ = builder.two_lane_road()
    p = _write(tmp_path, edit(text))
    with pytest.raises(MapError, match=pattern) as info:
        Lanelet2Source().load(p)
    assert str(p) in str(info.value)


def test_unknown_element_warns(tmp_path: Path) -> None:
    text, _ = builder.two_lane_road()
    with pytest.warns(MapWarning, match=r"unknown element <gadget> \(line \d+\) ignored"):
        m = Lanelet2Source().load(_write(tmp_path, text.replace("</osm>", "<gadget/></osm>")))
    assert len(m.lanes) == 4


# -- fuzzing ---------------------------------------------------------------------------------------
_SMALL = builder.two_lane_road()[0]
_SAMPLE = (DATA / "mapping_example.osm").read_text()
_NUM = re.compile(r"(?:lat|lon|ref|id)='(-?[0-9.eE+-]+)'")


def mutate(text: str, seed: int, kind: int) -> str:
    rng = random.Random(seed)
    if kind == 0:  # cut out a slice
        a = rng.randrange(len(text))
        return text[:a] + text[a + rng.randrange(1, 300):]
    if kind == 1:  # hostile numbers in coordinates and references
        spots = list(_NUM.finditer(text))
        out = text
        for m in sorted(rng.sample(spots, k=min(len(spots), rng.randint(1, 5))), key=lambda m: -m.start()):
            out = out[: m.start(1)] + rng.choice(["nan", "inf", "-1", "0", "1e308", "", "x", "91", "12"]) + out[m.end(1):]
        return out
    if kind == 2:  # drop an element or a member line
        lines = text.splitlines()
        for _ in range(rng.randint(1, 4)):
            lines.pop(rng.randrange(len(lines)))
        return "\n".join(lines)
    # retag: change type/subtype values
    tags = list(re.finditer(r"v='([^']*)'", text))
    out = text
    for m in sorted(rng.sample(tags, k=min(len(tags), rng.randint(1, 6))), key=lambda m: -m.start()):
        out = out[: m.start(1)] + rng.choice(["lanelet", "multipolygon", "crosswalk", "road", "no", "yes", "", "regulatory_element", "virtual"]) + out[m.end(1):]
    return out


def _load_or_map_error(text: str) -> None:
    fd, name = tempfile.mkstemp(suffix=".osm")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MapWarning)
            try:
                assert isinstance(Lanelet2Source().load(name), RoadMap)
            except MapError as exc:
                assert name in str(exc)
    finally:
        os.unlink(name)


# derandomize: the same examples on every run, so CI never fails on a newly drawn input (a flake);
# database=None: no .hypothesis/ folder written into the checkout
@settings(max_examples=30, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), kind=st.integers(0, 3))
def test_fuzzed_small_map_raises_only_map_error(seed: int, kind: int) -> None:
    _load_or_map_error(mutate(_SMALL, seed, kind))


@settings(max_examples=8, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), kind=st.integers(0, 3))
def test_fuzzed_sample_raises_only_map_error(seed: int, kind: int) -> None:
    _load_or_map_error(mutate(_SAMPLE, seed, kind))
