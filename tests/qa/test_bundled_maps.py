"""Answers on the bundled OpenDRIVE sample maps match what the .xodr files say (read by hand).

Reads them with the core's built-in OpenDRIVE reader.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from geovla_core.maps.samples import sample_map
from geovla_core.plugins import get_registry
from geovla_core.qa.probe import score_answer
from geovla_core.qa.scene import QAScene

def scene_on(name: str, lane_id: str, s: float) -> QAScene:
    from geovla_core.maps import load_map

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rmap = load_map(sample_map(name))
    lane = rmap.lanes[lane_id]
    p = lane.point_at(s)
    return QAScene(f"{name}-{lane_id}", rmap, (float(p[0]), float(p[1]), float(lane.heading_at(s))))


def truth(category: str, scene: QAScene) -> dict:
    gen = get_registry("qa_generator").get(category)
    out = {}
    for seed in range(40):
        pair = gen.generate(scene, np.random.default_rng(seed))
        assert score_answer(pair.answer, pair.truth)[0] == 1.0
        out.update(pair.truth)
    return out


def test_e6mini_middle_lane():
    # road 0, right side: lane -2 (3.65 m, broken mark), -3 (3.5 m, broken), -4 (3.9 m, solid), -5 "stop" (2.85 m)
    s = scene_on("e6mini.xodr", "0:0:-3", 100.0)
    lane = truth("lane", s)
    assert (lane["lane_count"], lane["ego_lane_from_left"], lane["ego_lane_from_right"]) == (3, 2, 2)
    assert (lane["left_line"], lane["right_line"]) == ("dashed", "dashed")
    b = truth("boundary", s)
    assert b["lane_width_m"] == pytest.approx(3.5, abs=0.01)
    assert b["right_boundary_m"] == pytest.approx(3.5 / 2 + 3.9, abs=0.01)   # to the outer edge of lane -4
    assert b["left_boundary_m"] == pytest.approx(3.5 / 2 + 3.65, abs=0.01)   # to the inner edge of lane -2
    assert b["right_edge"] == "shoulder"  # lane -5 is type "stop", the hard shoulder


def test_simple_4way_intersection_ahead():
    # road 0's right lane drives +s into junction 1 (four incoming roads) at s = 100
    i = truth("intersection", scene_on("simple_4way_intersection.xodr", "0:0:-1", 10.0))
    assert i["intersection_kind"] == "four_way" and i["intersection_arms"] == 4
    assert i["intersection_distance_m"] == pytest.approx(90.0, abs=0.5)


def test_curve_road_mixed_curves_left():
    # road 0 is an arc of curvature 0.005 (radius 200 m); its right lane centre lies 1.5 m outside: 201.5 m
    g = truth("geometry", scene_on("curve_road_mixed.xodr", "0:0:-1", 5.0))
    assert g["road_shape"] == "left" and g["radius_m"] == pytest.approx(201.5, rel=0.02)
    assert g["heading_change_deg"] == pytest.approx(np.degrees(50.0 / 201.5), abs=1.0)


def test_highway_split_ahead():
    # road 0: lane -4 opens at s = 50 beside lane -3, so lane -3 splits into two successors
    t = truth("topology", scene_on("highway_example_with_merge_and_split.xodr", "0:0:-3", 10.0))
    assert t["split_ahead"] == "yes" and t["successor_count"] == 2


def test_planning_scene_becomes_qa_scene():
    from geovla_core.qa.sources import qa_scene_from_scene
    from geovla_core.scenes.scene import AgentTracks, MapRef, Route, Scene
    from geovla_core.types import EgoState, Trajectory

    ref = MapRef.for_file(sample_map("e6mini.xodr"), "e6mini")
    base = scene_on("e6mini.xodr", "0:0:-3", 100.0)
    x, y, h = base.pose
    poses = np.zeros((51, 2, 3))
    poses[:, 0] = (x + 20 * np.cos(h), y + 20 * np.sin(h), h)   # a car 20 m ahead in the ego lane
    poses[:, 1] = (x - 30.0, y, h)
    valid = np.ones((51, 2), bool)
    valid[0, 1] = False                                         # not observed at the scene time
    tracks = AgentTracks(("a", "b"), ("car", "truck"), np.array([[4.5, 1.9], [8.0, 2.5]]), poses,
                         np.tile([[[5.0 * np.cos(h), 5.0 * np.sin(h)]]], (51, 2, 1)), valid)
    img = np.zeros((8, 8, 3), np.uint8)
    scene = Scene("tok", "generated", ref, np.array(base.pose), np.zeros((4, 3)), EgoState((12.0, 0.0), (0.5, 0.0)),
                  "straight", Trajectory(np.zeros((8, 3))), tracks, Route(("0:0:-3",), np.array([[x, y], [x + 1, y]])),
                  image=img)
    qs = qa_scene_from_scene(scene)
    assert qs.token == "tok" and qs.route == ["0:0:-3"] and qs.speed == 12.0
    assert [a.id for a in qs.agents] == ["a"] and qs.agents[0].speed == pytest.approx(5.0)
    assert qs.load_image() is img
    lead = truth("dyn_lead", qs)
    assert lead["lead_distance_m"] == pytest.approx(20.0, abs=0.3) and lead["lead_speed_mps"] == pytest.approx(5.0)
    assert truth("dyn_motion", qs)["ego_motion"] == "accelerating"
