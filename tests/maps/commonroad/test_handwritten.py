"""A CommonRoad map never seen before (written here), bad input, and the plugin through the hook."""

from __future__ import annotations

import numpy as np
import pytest
from geovla_core.maps.formats.commonroad import read_roadmap, read_tracks

from geovla_core.cli.main import main
from geovla_core.maps import (
    LineType,
    MapError,
    MapWarning,
    allowed_manoeuvres,
    ego_context,
    load_map,
    load_tracks,
    road_shape_ahead,
)
from geovla_core.plugins import get_plugin_manager, reset_plugin_manager

R = 60.0  # radius of the curved section's centre line
W = 3.5


def _two_lane_road(cr) -> str:
    """Lanelets 1 (left) and 2 (right), 100 m along +x, then 3 and 4 curving left by 60 degrees."""
    x = np.linspace(0.0, 100.0, 11)
    ys = {"1l": 2 * W, "1r": W, "2l": W, "2r": 0.0}
    body = [
        cr.lanelet(1, np.c_[x, x * 0 + ys["1l"]], np.c_[x, x * 0 + ys["1r"]], left_mark="solid", right_mark="dashed",
                   extra='<successor ref="3"/><adjacentRight ref="2" drivingDir="same"/><laneletType>urban</laneletType>'),
        cr.lanelet(2, np.c_[x, x * 0 + ys["2l"]], np.c_[x, x * 0 + ys["2r"]], left_mark="dashed", right_mark="solid",
                   extra='<successor ref="4"/><adjacentLeft ref="1" drivingDir="same"/><laneletType>urban</laneletType>'
                         '<trafficSignRef ref="100"/>'),
    ]
    t = np.linspace(0.0, np.pi / 3, 61)
    centre = np.array([100.0, W + R])  # circle centre: the road's middle line (y = W) has radius R
    def arc(r):
        return centre + np.c_[r * np.sin(t), -r * np.cos(t)]
    body.append(cr.lanelet(3, arc(R - W), arc(R), left_mark="solid", right_mark="dashed",
                           extra='<predecessor ref="1"/><adjacentRight ref="4" drivingDir="same"/>'))
    body.append(cr.lanelet(4, arc(R), arc(R + W), left_mark="dashed", right_mark="solid",
                           extra='<predecessor ref="2"/><adjacentLeft ref="3" drivingDir="same"/>'))
    body.append('<trafficSign id="100"><trafficSignElement><trafficSignID>274</trafficSignID>'
                "<additionalValue>13.89</additionalValue></trafficSignElement><virtual>false</virtual></trafficSign>")
    states = "".join(
        f"<state><position><point><x>{5.0 + 1.5 * k}</x><y>{W / 2}</y></point></position>"
        f"<orientation><exact>0.0</exact></orientation><time><exact>{k}</exact></time>"
        f"<velocity><exact>15.0</exact></velocity></state>" for k in range(1, 4))
    body.append('<dynamicObstacle id="900"><type>truck</type><shape><rectangle><length>9.5</length><width>2.5</width>'
                "</rectangle></shape><initialState><position><point><x>5.0</x><y>1.75</y></point></position>"
                "<orientation><exact>0.0</exact></orientation><time><exact>0</exact></time>"
                f"<velocity><exact>15.0</exact></velocity></initialState><trajectory>{states}</trajectory></dynamicObstacle>")
    return "\n".join(body)


def test_unseen_map_gives_sensible_answers(cr, write_xml):
    p = write_xml(_two_lane_road(cr))
    m = read_roadmap(p)
    assert set(m.lanes) == {"1", "2", "3", "4"} and m.name == "TEST_Hand-1_1_T-1"
    ctx = ego_context(m, (50.0, 1.75, 0.0))
    assert ctx.lane_id == "2" and ctx.position.lane_count == 2
    assert (ctx.position.index_from_left, ctx.position.index_from_right) == (2, 1)
    assert (ctx.left_line, ctx.right_line) == (LineType.DASHED, LineType.SOLID)
    assert ctx.speed_limit == pytest.approx(13.89)
    assert ctx.distances.lane_width == pytest.approx(W)
    assert ctx.distances.to_right_road_edge == pytest.approx(1.75)
    assert ctx.distances.to_left_road_edge == pytest.approx(W + 1.75)
    assert ctx.manoeuvres.lane_change_left and not ctx.manoeuvres.lane_change_right
    assert ctx.junction is None and ctx.events == ()
    # the centre line of lanelet 4 (mean of the bounds at R and R + W) has radius R + W/2
    shape = road_shape_ahead(m, "4", 10.0, 40.0)
    assert shape.kind == "curve_left"
    assert shape.mean_curvature == pytest.approx(1.0 / (R + W / 2), rel=2e-3)
    ahead = road_shape_ahead(m, "2", 60.0, 80.0)  # 40 m straight then 40 m of curve
    assert ahead.lane_ids == ("2", "4") and ahead.heading_change == pytest.approx(40.0 / (R + W / 2), rel=5e-3)
    assert not allowed_manoeuvres(m, "1", 10.0).lane_change_left  # solid on the left
    (tr,) = read_tracks(p)
    assert (tr.id, tr.obstacle_type, tr.length) == ("900", "truck", 9.5)
    np.testing.assert_allclose(tr.xy[:, 0], [5.0, 6.5, 8.0, 9.5])
    np.testing.assert_allclose(tr.times, [0.0, 0.1, 0.2, 0.3])


def test_unseen_map_in_2018b_obstacle_form(cr, write_xml):
    body = _two_lane_road(cr).replace("<dynamicObstacle", "<obstacle").replace("</dynamicObstacle>", "</obstacle>")
    body = body.replace('<obstacle id="900">', '<obstacle id="900"><role>dynamic</role>')
    p = write_xml(body, version="2018b")
    assert [t.id for t in read_tracks(p)] == ["900"]
    static = body.replace("<role>dynamic</role>", "<role>static</role>")
    assert read_tracks(write_xml(static, name="static.xml", version="2018b")) == []


@pytest.mark.parametrize("mutate, message", [
    (lambda s: s[: len(s) // 2], r"hand\.xml: malformed XML at line \d+"),
    (lambda s: s.replace('<successor ref="3"/>', '<successor ref="99"/>'), r"hand\.xml, lane 1: successor '99' does not exist"),
    (lambda s: s.replace("<x>0.0</x>", "<x>zero</x>", 1), r"hand\.xml, lanelet 1 \(line \d+\) <leftBound>, point 0: <x> is not a number"),
    (lambda s: s.replace("<x>0.0</x>", "<x>nan</x>", 1), r"lanelet 1 .*<x> is not finite"),
    (lambda s: s.replace('drivingDir="same"', 'drivingDir="sideways"', 1), r"lanelet 1 .*drivingDir must be same or opposite"),
    (lambda s: s.replace('<lanelet id="2">', '<lanelet id="1">'), r"lanelet 1 \(line \d+\): duplicate lanelet id"),
    (lambda s: s.replace("<commonRoad ", "<openDrive ").replace("</commonRoad>", "</openDrive>"), r"not a CommonRoad file"),
    (lambda s: s.replace("<exact>2</exact>", "<exact>1</exact>"), r"dynamicObstacle 900 .*duplicate time steps"),
    (lambda s: s.replace("<length>9.5</length>", ""), r"dynamicObstacle 900 .*missing <length>"),
])
def test_bad_input_names_file_and_element(cr, write_xml, mutate, message):
    text = (write_xml(_two_lane_road(cr))).read_text()
    p = write_xml("", name="hand.xml")
    p.write_text(mutate(text))
    with pytest.raises(MapError, match=message):
        read_roadmap(p)
        read_tracks(p)


def test_empty_bound_and_no_lanelets(cr, write_xml):
    one_point = cr.lanelet(7, [[0, 1]], [[0, 0], [5, 0]])
    with pytest.raises(MapError, match=r"lanelet 7 .*<leftBound> needs at least 2 points, has 1"):
        read_roadmap(write_xml(one_point))
    with pytest.raises(MapError, match="has no <lanelet> elements"):
        read_roadmap(write_xml("<location/>", name="empty.xml"))


def test_unknown_elements_and_self_intersection_warn_with_ids(cr, write_xml):
    bow = cr.lanelet(5, [[0, 1], [10, -1]], [[0, -1], [10, 1]], extra="<hoverLane/>")
    with pytest.warns(MapWarning) as rec:
        m = read_roadmap(write_xml(bow + "<spaceStation/>"))
    text = " | ".join(str(w.message) for w in rec)
    assert "lane 5: self-intersecting lane outline repaired" in text
    assert "<hoverLane> in" in text and "lanelet 5" in text and "<spaceStation>" in text
    assert m.lanes["5"].polygon.is_valid


def test_through_the_hook_and_cli(cr, write_xml, monkeypatch, capsys, samples, tmp_path):
    """Built in: with every entry-point plugin off, the core registers the reader through the ordinary hook."""
    monkeypatch.setenv("GEOVLA_DISABLE_PLUGIN_AUTOLOAD", "1")
    reset_plugin_manager()
    try:
        manager = get_plugin_manager()
        assert "commonroad" in manager.registry("map_source")
        assert manager.records["geovla_core.maps.formats.commonroad.plugin"].registered["map_source"] == ["commonroad"]
        p = write_xml(_two_lane_road(cr))
        assert len(load_map(p).lanes) == 4 and len(load_tracks(p)) == 1
        for name, path in samples.items():
            assert main(["map", "info", str(path)]) == 0, name
            assert "format:            commonroad-20" in capsys.readouterr().out
        assert main(["map", "plot", str(samples["ZAM_Tutorial-1_1_T-1"]), "-o", str(tmp_path / "z.png"), "--dpi", "30"]) == 0
        assert (tmp_path / "z.png").stat().st_size > 1000
    finally:
        reset_plugin_manager()


def test_crosswalk_lanelets_become_crosswalks(cr, write_xml):
    road = cr.lanelet(1, [[0, 3.5], [50, 3.5]], [[0, 0], [50, 0]], extra="<laneletType>urban</laneletType>")
    walk = cr.lanelet(2, [[20, -2], [20, 6]], [[23, -2], [23, 6]],
                      extra="<laneletType>crosswalk</laneletType><laneletType>urban</laneletType>")
    m = read_roadmap(write_xml(road + walk))
    assert list(m.crosswalks) == ["2"] and m.crosswalks["2"].polygon.area == pytest.approx(24.0)
    assert not m.lanes["2"].drivable and m.lanes["2"].attributes["lanelet_types"] == ["crosswalk", "urban"]
    assert m.drivable_area.area == pytest.approx(50 * 3.5)
