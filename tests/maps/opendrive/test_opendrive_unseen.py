"""A map the reader has never seen, written here: spiral, arc, poly3, paramPoly3, lane offset, a
widening lane (split), a contact at a road's end, left-hand traffic. Positions of the second road are
computed independently (scipy quadrature of the clothoid), so the joint checks the geometry."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from geovla_core.maps.formats.opendrive import read_opendrive
from scipy.integrate import quad

from geovla_core.maps import LineType
from geovla_core.maps.queries import boundary_line_types, ego_lane, lane_position
from geovla_core.maps.shape import road_shape_ahead

K = 0.02  # curvature at the end of the spiral and of the arc


def _road10_end() -> tuple[float, float, float]:
    """End pose of road 10: 50 m line, 30 m clothoid 0 -> K, 40 m arc K, from (0, 0) heading 0."""
    th = lambda s: 0.5 * K / 30.0 * s * s
    x = 50.0 + quad(lambda s: math.cos(th(s)), 0, 30)[0]
    y = quad(lambda s: math.sin(th(s)), 0, 30)[0]
    h = th(30.0)
    x2 = x + (math.sin(h + K * 40) - math.sin(h)) / K
    y2 = y - (math.cos(h + K * 40) - math.cos(h)) / K
    return x2, y2, h + K * 40


def _lane(lid: int, width: str, mark: str, succ: int | None = None, pred: int | None = None) -> str:
    link = "".join(f'<{k} id="{v}"/>' for k, v in (("predecessor", pred), ("successor", succ)) if v is not None)
    return f'<lane id="{lid}" type="driving"><link>{link}</link><width sOffset="0" {width}/><roadMark sOffset="0" type="{mark}"/></lane>'


def _center(mark: str = "solid") -> str:
    return f'<center><lane id="0" type="none"><roadMark sOffset="0" type="{mark}"/></lane></center>'


W35, W325 = 'a="3.5" b="0" c="0" d="0"', 'a="3.25" b="0" c="0" d="0"'


def unseen_xodr() -> str:
    x, y, h = _road10_end()
    return f"""<?xml version="1.0"?>
<OpenDRIVE><header revMajor="1" revMinor="6" name="unseen"/>
 <road id="10" junction="-1" length="120">
  <link><successor elementType="road" elementId="20" contactPoint="start"/></link>
  <type s="0" type="rural"><speed max="80" unit="km/h"/></type>
  <planView>
   <geometry s="0" x="0" y="0" hdg="0" length="50"><line/></geometry>
   <geometry s="50" x="50" y="0" hdg="0" length="30"><spiral curvStart="0" curvEnd="{K}"/></geometry>
   <geometry s="80" x="{50 + quad(lambda s: math.cos(0.5 * K / 30 * s * s), 0, 30)[0]}"
             y="{quad(lambda s: math.sin(0.5 * K / 30 * s * s), 0, 30)[0]}" hdg="{0.5 * K * 30}" length="40"><arc curvature="{K}"/></geometry>
  </planView>
  <lanes>
   <laneOffset s="0" a="0.3" b="0" c="0" d="0"/>
   <laneSection s="0">
    <left>{_lane(1, W35, "solid", pred=1)}</left>{_center()}
    <right>{_lane(-1, W35, "broken", succ=-1)}{_lane(-2, W325, "solid", succ=-2)}</right>
   </laneSection>
   <laneSection s="80">
    <left>{_lane(1, W35, "solid", succ=1)}</left>{_center()}
    <right>{_lane(-1, W35, "broken", pred=-1, succ=-1)}{_lane(-2, W325, "broken", pred=-2, succ=-2)}{_lane(-3, 'a="0" b="0.0875" c="0" d="0"', "solid", succ=-3)}</right>
   </laneSection>
  </lanes>
  <objects>
   <object type="crosswalk" id="7" s="30" t="0" hdg="0" length="4" width="14"/>
   <object type="crosswalk" id="8" s="40" t="0"><outline><cornerRoad s="40" t="-7"/><cornerRoad s="43" t="-7"/><cornerRoad s="43" t="4"/><cornerRoad s="40" t="4"/></outline></object>
   <object type="pole" id="9" s="10" t="5"/>
  </objects>
  <userData code="ignored"/>
 </road>
 <road id="20" junction="-1" length="50">
  <link><predecessor elementType="road" elementId="10" contactPoint="end"/></link>
  <planView>
   <geometry s="0" x="{x}" y="{y}" hdg="{h}" length="30"><poly3 a="0" b="0" c="0.001" d="0"/></geometry>
   <geometry s="30" x="{x + 30 * math.cos(h) - 0.9 * math.sin(h)}" y="{y + 30 * math.sin(h) + 0.9 * math.cos(h)}" hdg="{h + math.atan(0.06)}" length="20">
     <paramPoly3 aU="0" bU="1" cU="0" dU="0" aV="0" bV="0" cV="0" dV="0" pRange="arcLength"/></geometry>
  </planView>
  <lanes>
   <laneOffset s="0" a="0.3" b="0" c="0" d="0"/>
   <laneSection s="0">
    <left>{_lane(1, W35, "solid", succ=1)}</left>{_center()}
    <right>{_lane(-1, W35, "broken", pred=-1)}{_lane(-2, W325, "broken", pred=-2)}{_lane(-3, 'a="3.5" b="0" c="0" d="0"', "solid", pred=-3)}</right>
   </laneSection>
  </lanes>
 </road>
</OpenDRIVE>"""


@pytest.fixture(scope="module")
def unseen(tmp_path_factory):
    path = tmp_path_factory.mktemp("od") / "unseen.xodr"
    path.write_text(unseen_xodr())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return read_opendrive(path, resolution=0.5)


def test_unseen_map_topology(unseen) -> None:
    m = unseen
    assert len(m.lanes) == 3 + 4 + 4
    assert sorted(m.lanes["10:0:-2"].successors) == ["10:1:-2", "10:1:-3"]  # widening lane = split
    assert m.lanes["10:1:-3"].successors == ["20:0:-3"]
    assert m.lanes["10:1:-1"].successors == ["20:0:-1"]
    assert m.lanes["20:0:1"].successors == ["10:1:1"] and m.lanes["10:0:1"].successors == []
    assert m.lanes["10:0:-1"].speed_limit == pytest.approx(80 / 3.6)
    assert boundary_line_types(m, "10:0:-1") == (LineType.SOLID, LineType.DASHED)
    assert m.lanes["10:0:-2"].right.line_type is LineType.SOLID  # its own outer mark, "solid"


def test_unseen_map_crosswalks(unseen) -> None:
    cw = unseen.crosswalks
    assert sorted(cw) == ["10:7", "10:8"]  # the pole is not a crosswalk
    # 4 m along the road x 14 m across, centred on the reference line at s=30 (the straight part)
    assert cw["10:7"].polygon.bounds == pytest.approx((28.0, -7.0, 32.0, 7.0), abs=1e-6)
    assert cw["10:8"].polygon.area == pytest.approx(3 * 11, rel=1e-6)


def test_unseen_map_geometry(unseen) -> None:
    m = unseen
    x, y, h = _road10_end()
    # the reader's road 10 ends where the independent quadrature says: lane -1's centre is 0.3 - 1.75 m left
    c = m.lanes["10:1:-1"].centerline[-1]
    expect = np.array([x, y]) + (0.3 - 1.75) * np.array([-math.sin(h), math.cos(h)])
    assert np.linalg.norm(c - expect) < 0.01
    assert np.linalg.norm(m.lanes["20:0:-1"].centerline[0] - c) < 0.01
    # poly3 then paramPoly3 join without a kink: the heading at the joint is continuous
    lane = m.lanes["20:0:-1"]
    s30 = float(lane.project(lane.centerline[0])) + 30.0
    assert float(lane.heading_at(s30 - 0.6)) == pytest.approx(float(lane.heading_at(s30 + 0.6)), abs=0.01)
    assert m.lanes["10:0:-2"].width == pytest.approx(3.25, abs=0.01)
    assert m.lanes["10:1:-3"].width == pytest.approx(0.0875 * 40 / 2, rel=0.05)
    # driving on lane -1 at s=20: the queries find it, two lanes in its direction, it is the left one
    match = ego_lane(m, (20.0, 0.3 - 1.75, 0.0))
    assert match is not None and match.lane_id == "10:0:-1" and abs(match.lateral_offset) < 0.01
    pos = lane_position(m, "10:0:-1")
    assert (pos.lane_count, pos.index_from_left) == (2, 1)
    shape = road_shape_ahead(m, "10:0:-1", 10.0, distance=30.0)
    assert shape.kind == "straight"
    curve = road_shape_ahead(m, "10:1:-1", 0.0, distance=40.0)  # the 40 m arc, 1.45 m right of the reference
    assert curve.kind == "curve_left" and curve.turn_radius == pytest.approx(1 / K + 1.45, rel=0.01)


def test_left_hand_traffic(tmp_path: Path) -> None:
    xml = f"""<OpenDRIVE><header/><road id="1" junction="-1" length="40" rule="LHT">
      <planView><geometry s="0" x="0" y="0" hdg="0" length="40"><line/></geometry></planView>
      <lanes><laneSection s="0"><left>{_lane(1, W35, "broken")}</left>{_center()}<right>{_lane(-1, W35, "solid")}</right></laneSection></lanes>
    </road></OpenDRIVE>"""
    path = tmp_path / "lht.xodr"
    path.write_text(xml)
    m = read_opendrive(path)
    # LHT: lane 1 (left of the reference line) drives along +x, lane -1 against it
    assert m.lanes["1:0:1"].centerline[-1][0] > m.lanes["1:0:1"].centerline[0][0]
    assert m.lanes["1:0:-1"].centerline[-1][0] < m.lanes["1:0:-1"].centerline[0][0]
    # lane 1's driver has the centre line on the right, its own broken mark on the left
    assert boundary_line_types(m, "1:0:1") == (LineType.DASHED, LineType.SOLID)
    assert (m.lanes["1:0:1"].right_neighbor, m.lanes["1:0:1"].right_same_direction) == ("1:0:-1", False)
