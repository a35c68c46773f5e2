"""Hand-checked answers: hand-built maps (geovla_core.maps.synthetic) whose facts follow from how they
are built, and the registered generators' answers and truths on them."""

from __future__ import annotations

import numpy as np
import pytest

from geovla_core.plugins import get_registry
from geovla_core.qa.categories import DYNAMIC_CATEGORIES, STATIC_CATEGORIES
from geovla_core.qa.facts import FACTS
from geovla_core.qa.generators import builtin_generators
from geovla_core.qa.probe import score_answer


def facts(category: str, scene) -> dict:
    """Union of the truths of every phrasing the category's generator offers at the scene."""
    gen = get_registry("qa_generator").get(category)
    f = gen.facts(scene)
    if f is None:
        return None
    out = {}
    for variant in gen.variants:
        for seed in range(4):
            pair = variant(f, np.random.default_rng(seed))
            if pair is not None:
                out.update(pair.truth)
    return out


def answers(category: str, scene) -> list[str]:
    gen = get_registry("qa_generator").get(category)
    return sorted({gen.generate(scene, np.random.default_rng(s)).answer for s in range(30)})


def test_every_category_is_registered_through_the_hook():
    reg = get_registry("qa_generator")
    for cat in STATIC_CATEGORIES + DYNAMIC_CATEGORIES:
        gen = reg.get(cat)
        assert gen.category == cat and gen.kind == ("dynamic" if cat.startswith("dyn_") else "static")


def test_straight_three_lane_road(scenes):
    s = scenes["straight"]  # ego in L1 (middle of three), 50 m along a 200 m road, one oncoming lane on the left
    assert facts("lane", s) == {"lane_count": 3, "ego_lane_from_left": 2, "ego_lane_from_right": 2,
                                "left_line": "dashed", "right_line": "dashed",
                                "lane_change_left": "allowed", "lane_change_right": "allowed"}
    b = facts("boundary", s)
    # road edges: right edge at y = 0, left edge beyond L0 and the oncoming lane at y = 4 * 3.5 = 14
    assert b["left_boundary_m"] == pytest.approx(14.0 - 5.25, abs=1e-6)
    assert b["right_boundary_m"] == pytest.approx(5.25, abs=1e-6)
    assert b["lane_width_m"] == pytest.approx(3.5, abs=1e-6)
    assert b["offroad_risk"] == "low" and b["right_edge"] == "road_border"
    assert "about 8.8 m from the left road boundary and about 5.2 m from the right" in " ".join(answers("boundary", s))
    assert facts("geometry", s)["road_shape"] == "straight"
    assert facts("intersection", s) is None  # no junction on this map: no meaningful answer
    t = facts("topology", s)
    assert t["merge_ahead"] == "no" and t["split_ahead"] == "no" and t["successor_count"] == 0
    assert (t["maneuver_straight"], t["maneuver_left"], t["maneuver_right"]) == ("allowed", "not_allowed", "not_allowed")


def test_arc_radius_and_heading_change(scenes):
    g = facts("geometry", scenes["arc"])  # 100 m radius, turning left; 50 m look-ahead = 0.5 rad
    assert g["road_shape"] == "left"
    assert g["radius_m"] == pytest.approx(100.0, rel=0.02)
    assert g["heading_change_deg"] == pytest.approx(np.degrees(0.5), abs=1.0)
    assert any("curves to the left ahead, with a radius of about 100 m" in a for a in answers("geometry", scenes["arc"]))


@pytest.mark.parametrize("name, kind, arms, left", [("four_way", "four_way", 4, "allowed"),
                                                   ("t_junction", "three_way", 3, "not_allowed")])
def test_junctions(scenes, name, kind, arms, left):
    s = scenes[name]  # ego 20 m along the 60 m incoming arm in0: the junction starts 40 m ahead
    i = facts("intersection", s)
    assert i["intersection_kind"] == kind and i["intersection_arms"] == arms
    assert i["intersection_distance_m"] == pytest.approx(40.0, abs=0.5)
    t = facts("topology", s)
    # from in0 (heading west) arm 1 (north) is a right turn, arm 2 (west) straight on, arm 3 (south) a left turn
    assert (t["maneuver_straight"], t["maneuver_right"], t["maneuver_left"]) == ("allowed", "allowed", left)
    assert t["successor_count"] == arms - 1
    lane = facts("lane", s)
    assert lane["lane_change_left"] == "not_allowed"  # the lane on the left is the oncoming one


def test_split_and_merge(scenes):
    sp, mg = facts("topology", scenes["split"]), facts("topology", scenes["merge"])
    assert (sp["split_ahead"], sp["merge_ahead"], sp["successor_count"]) == ("yes", "no", 2)
    assert (mg["split_ahead"], mg["merge_ahead"], mg["successor_count"]) == ("no", "yes", 1)
    assert any("splits in about 50 m" in a for a in answers("topology", scenes["split"]))


def test_dynamic_facts(scenes):
    s = scenes["straight"]  # ego at (50, 5.25) at 10 m/s braking; see conftest for the agents
    assert facts("dyn_count", s) == {"vehicle_count": 2, "pedestrian_count": 1, "cyclist_count": 0}
    lead = facts("dyn_lead", s)
    assert lead["lead_distance_m"] == pytest.approx(30.0, abs=0.1) and lead["lead_speed_mps"] == pytest.approx(8.0)
    c = facts("dyn_closing", s)  # the slower lead, the faster truck behind and the pedestrian ahead all close in
    assert c["closing_count"] == 3
    assert c["closing_distance_m"] == pytest.approx(np.hypot(5.0, 3.5), abs=0.01)
    assert c["closing_speed_mps"] == pytest.approx(3.0 * 5.0 / np.hypot(5.0, 3.5), abs=0.01)
    n = facts("dyn_nearest", s)
    assert (n["nearest_type"], n["nearest_position"]) == ("truck", "behind")
    m = facts("dyn_motion", s)
    assert m == {"ego_speed_mps": 10.0, "ego_motion": "decelerating", "moving_count": 2, "stationary_count": 1}
    assert facts("dyn_lead", scenes["arc"]) is None and facts("dyn_nearest", scenes["arc"]) is None


def test_own_answers_score_full_and_truth_keys_are_known(scenes):
    for scene in scenes.values():
        for gen in builtin_generators():
            for seed in range(6):
                pair = gen.generate(scene, np.random.default_rng(seed))
                if pair is None:
                    continue
                assert set(pair.truth) <= set(FACTS), pair.truth
                score, detail = score_answer(pair.answer, pair.truth)
                assert score == 1.0, (pair.answer, detail)


def test_generation_is_deterministic_and_varies_phrasing(scenes):
    gen = get_registry("qa_generator").get("boundary")
    a = [gen.generate(scenes["straight"], np.random.default_rng(7)) for _ in range(2)]
    assert a[0] == a[1]
    questions = {gen.generate(scenes["straight"], np.random.default_rng(s)).question for s in range(40)}
    assert len(questions) >= 5
