"""Logged CommonRoad egos: histories and futures match the XML states they come from.

The XML is read here independently with lxml (position point or rectangle/circle centre, orientation
exact or the middle of its interval, time step x timeStepSize), converted to the Pacifica rear axle
(1.461 m behind the box centre along the heading) and compared with the scene's world poses.
"""

import numpy as np
import pytest
from lxml import etree

from geovla_core.maps import load_tracks
from geovla_core.scenes.logged import logged_scenes
from geovla_core.scenes.scene import MapRef

from .conftest import map_path


def _value(el):
    ex = el.find("exact")
    if ex is not None:
        return float(ex.text)
    return 0.5 * (float(el.findtext("intervalStart")) + float(el.findtext("intervalEnd")))


def _xml_states(path, obstacle_id):
    root = etree.parse(str(path)).getroot()
    dt = float(root.get("timeStepSize"))
    obs = root.xpath(f"(dynamicObstacle|obstacle)[@id='{obstacle_id}']")[0]
    states = [obs.find("initialState")] + obs.findall("trajectory/state")
    out = []
    for st in states:
        pos = st.find("position")
        centre = pos.find("point")
        if centre is None:
            centre = pos.find(".//center")
        out.append((_value(st.find("time")) * dt, float(centre.findtext("x")), float(centre.findtext("y")),
                    _value(st.find("orientation"))))
    return np.array(out)


def _expected_rear_axle(states, times):
    t, x, y, h = states.T
    hu = np.unwrap(h)
    xi, yi, hi = np.interp(times, t, x), np.interp(times, t, y), np.interp(times, t, hu)
    return np.column_stack([xi - 1.461 * np.cos(hi), yi - 1.461 * np.sin(hi), hi])


def _angle_diff(a, b):
    return np.abs((a - b + np.pi) % (2 * np.pi) - np.pi)


@pytest.mark.parametrize("rel", ["commonroad/USA_US101-4_1_T-1.xml", "commonroad/DEU_A9-3_1_T-1.xml"])
def test_histories_and_futures_match_the_xml(load, rel):
    rmap = load(rel)
    path = map_path(rel)
    scenes = logged_scenes(rmap, MapRef.for_file(path, rmap.name), load_tracks(path), stride_s=1.0)
    assert len(scenes) >= 5
    for sc in scenes[:: max(1, len(scenes) // 8)]:
        states = _xml_states(path, sc.meta["ego_track"])
        t0 = sc.meta["t0"]
        hist = _expected_rear_axle(states, t0 + np.array([-1.5, -1.0, -0.5, 0.0]))
        fut = _expected_rear_axle(states, t0 + 0.5 * np.arange(1, 9))
        got_h, got_f = sc.history_world(), sc.expert_world()
        np.testing.assert_allclose(got_h[:, :2], hist[:, :2], atol=2e-3)
        np.testing.assert_allclose(got_f[:, :2], fut[:, :2], atol=2e-3)
        assert _angle_diff(got_h[:, 2], hist[:, 2]).max() < 1e-4
        assert _angle_diff(got_f[:, 2], fut[:, 2]).max() < 1e-4
        np.testing.assert_allclose(sc.history[-1], 0.0, atol=1e-9)  # the current pose is the ego origin
        assert sc.meta["ego_track"] not in sc.agents.ids


def test_agents_are_the_other_logged_vehicles_at_10hz(load):
    rel = "commonroad/DEU_A9-3_1_T-1.xml"  # logged at 0.2 s: odd 0.1 s frames are interpolated
    rmap = load(rel)
    path = map_path(rel)
    sc = logged_scenes(rmap, MapRef.for_file(path, rmap.name), load_tracks(path))[0]
    assert sc.agents.num_frames == 51 and sc.agents.interval_s == pytest.approx(0.1)
    j = int(np.argmax(sc.agents.valid.sum(axis=0)))
    ok = sc.agents.valid[:, j]
    assert ok.sum() >= 30  # DEU_A9 logs 6 s: frames past the log are marked invalid
    states = _xml_states(path, sc.agents.ids[j])
    times = sc.meta["t0"] + 0.1 * np.arange(51)
    t, x, y, _ = states.T
    assert times[ok].max() <= t.max() + 1e-6 and (times[~ok] > t.max()).all()
    np.testing.assert_allclose(sc.agents.poses[ok, j, 0], np.interp(times[ok], t, x), atol=1e-6)
    np.testing.assert_allclose(sc.agents.poses[ok, j, 1], np.interp(times[ok], t, y), atol=1e-6)


def test_ego_state_and_route(load):
    rel = "commonroad/USA_US101-4_1_T-1.xml"
    rmap = load(rel)
    path = map_path(rel)
    for sc in logged_scenes(rmap, MapRef.for_file(path, rmap.name), load_tracks(path), stride_s=2.0):
        # speed from the positions matches the spacing of the future poses to within the log's noise
        v = sc.ego_state.velocity[0]
        step = np.linalg.norm(sc.expert.poses[0, :2])
        assert abs(v * 0.5 - step) < 1.5
        assert sc.route is not None and len(sc.route.lane_ids) >= 1
        assert all(i in rmap.lanes for i in sc.route.lane_ids)
