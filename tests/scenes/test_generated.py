import numpy as np
import pytest

from geovla_core.scenes.frames import ego_to_world_poses
from geovla_core.scenes.generated import GeneratorConfig, generate_scene
from geovla_core.scenes.idm import speed_profile
from geovla_core.scenes.routing import chain_path, maneuver_candidates
from geovla_core.scenes.scene import MapRef

from .conftest import map_path

REL = "opendrive/simple_4way_intersection.xodr"


def _gen(rmap, seed, maneuver=None):
    for attempt in range(20):
        rng = np.random.default_rng(np.random.SeedSequence([seed, attempt]))
        sc = generate_scene(rmap, MapRef.for_file(map_path(REL), rmap.name), f"t{seed}", rng, maneuver=maneuver)
        if sc is not None:
            return sc
    raise AssertionError("no scene in 20 attempts")


def test_deterministic_for_a_seed(load):
    rmap = load(REL)
    a, b = _gen(rmap, 7), _gen(rmap, 7)
    np.testing.assert_array_equal(a.expert.poses, b.expert.poses)
    np.testing.assert_array_equal(a.agents.poses, b.agents.poses)
    assert a.command == b.command
    c = _gen(rmap, 8)
    assert not np.array_equal(a.expert.poses, c.expert.poses) or a.agents.num_agents != c.agents.num_agents


@pytest.mark.parametrize("maneuver, command", [("left_turn", "LEFT"), ("right_turn", "RIGHT")])
def test_turns_through_the_intersection(load, maneuver, command):
    rmap = load(REL)
    got = [_gen(rmap, s, maneuver) for s in range(10)]
    # the ego is at the junction: NAVSIM's rule gives the turn command, and the expert turns within 4 s
    # (unless it has to wait for crossing traffic)
    assert sum(sc.command.name == command for sc in got) >= 5
    assert sum(sc.scenario == maneuver for sc in got) >= 4
    for sc in got:
        assert sc.route is not None and any(rmap.lanes[i].in_intersection for i in sc.route.lane_ids)


def test_expert_is_continuous_legal_and_comfortable(load):
    rmap = load(REL)
    cfg = GeneratorConfig()
    for seed in range(8):
        sc = _gen(rmap, seed)
        poses = np.vstack([sc.history, sc.expert.poses])  # 2 Hz from -1.5 s to 4 s
        steps = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1)
        v = steps / 0.5
        limit = max([l.speed_limit or cfg.default_speed_limit for l in rmap.lanes.values()])
        assert v.max() <= limit * 1.05 + 0.2
        assert np.abs(np.diff(v)).max() / 0.5 < 4.0  # no jumps in speed between 0.5 s samples
        assert abs(sc.ego_state.velocity[0] - v[2:4].mean()) < 2.0
        # the expert stays on the map's drivable area (rear axle)
        world = ego_to_world_poses(sc.expert.poses, sc.ego_pose)
        assert all(rmap.lanes_at(p[:2], drivable_only=True) for p in world)
        assert sc.agents.num_frames == 51 and sc.agents.valid.all()


def test_curve_speed_profile_bounds_lateral_acceleration(load):
    rmap = load("opendrive/curve_road_mixed.xodr")
    lane = next(l for l in rmap.lanes.values() if l.drivable)
    path = chain_path(rmap, [lane.id])
    v = speed_profile(path, default_limit=30.0, factor=1.0, params=GeneratorConfig().idm, end_speed=None)
    lat = v**2 * np.abs(path.curvature)
    assert lat.max() <= GeneratorConfig().idm.a_lat + 1e-6
    assert v.max() <= 30.0 + 1e-9


def test_maneuver_candidates_on_a_highway_with_merges(load):
    rmap = load("opendrive/highway_example_with_merge_and_split.xodr")
    c = maneuver_candidates(rmap)
    assert c["lane_change_left"] and c["lane_change_right"] and c["merge"]
