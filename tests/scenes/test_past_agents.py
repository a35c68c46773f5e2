"""Past agent states (``Scene.past_agents``): stored by every builder at the history times, round-tripped
through the dataset record, optional for older datasets; ``ego_pose_at`` / ``agents_at`` read them."""

import json

import numpy as np
import pytest

from geovla_core.errors import ValidationError
from geovla_core.maps import load_tracks
from geovla_core.scenes.dataset import record_to_scene
from geovla_core.scenes.logged import logged_scenes, track_states
from geovla_core.scenes.scene import MapRef

from .conftest import map_path
from .test_generated import REL, _gen


def test_generated_scene_stores_the_agents_at_the_history_times(load):
    rmap = load(REL)
    sc = _gen(rmap, 3)
    past = sc.past_agents
    assert past is not None and past.num_frames == 4 and past.interval_s == pytest.approx(0.5)
    assert past.ids == sc.agents.ids and sc.agents.num_agents > 0
    np.testing.assert_allclose(past.poses[0], sc.agents.poses[0])  # frame 0 is now, in both
    # an agent moving forward was behind (along its heading) where it is now
    moving = np.linalg.norm(sc.agents.velocity[0], axis=1) > 1.0
    if moving.any():
        d = sc.agents.poses[0, moving, :2] - past.poses[2, moving, :2]
        h = past.poses[2, moving, 2]
        assert (d[:, 0] * np.cos(h) + d[:, 1] * np.sin(h) > 0).all()
    poses, sizes, types = sc.agents_at(-1.0)
    np.testing.assert_allclose(poses, past.poses[2])
    assert sizes.shape == (sc.agents.num_agents, 2) and types == sc.agents.types
    np.testing.assert_allclose(sc.agents_at(2.0)[0], sc.agents.poses[20])


def test_ego_pose_at_reads_history_and_expert(load):
    sc = _gen(load(REL), 4)
    np.testing.assert_allclose(sc.ego_pose_at(0.0), sc.ego_pose)
    np.testing.assert_allclose(sc.ego_pose_at(-1.0), sc.history_world()[1])
    np.testing.assert_allclose(sc.ego_pose_at(1.0), sc.expert_world()[1])
    with pytest.raises(ValidationError, match="no history pose at -2"):
        sc.ego_pose_at(-2.0)
    with pytest.raises(ValidationError, match="no expert pose at \\+0.3"):
        sc.ego_pose_at(0.3)
    with pytest.raises(ValidationError, match="no agent frame at -0.7"):
        sc.agents_at(-0.7)


def test_record_round_trip_and_older_records_without_past_agents(load):
    sc = _gen(load(REL), 5)
    rec = json.loads(json.dumps(sc.to_record(None)))
    back = record_to_scene(rec, "scenes.jsonl:1", load_image=False)
    np.testing.assert_allclose(back.past_agents.poses, sc.past_agents.poses, atol=1e-4)
    assert back.past_agents.interval_s == pytest.approx(0.5)
    rec.pop("past_agents")  # a dataset written before past agents were stored
    old = record_to_scene(rec, "scenes.jsonl:1", load_image=False)
    assert old.past_agents is None and "past_agents" not in old.to_record(None)
    np.testing.assert_allclose(old.agents_at(1.0)[0], sc.agents.poses[10], atol=1e-4)
    with pytest.raises(ValidationError, match="no past agent states"):
        old.agents_at(-1.0)


def test_logged_scene_past_agents_match_the_log(load):
    rel = "commonroad/DEU_A9-3_1_T-1.xml"
    rmap = load(rel)
    path = map_path(rel)
    tracks = {t.id: t for t in load_tracks(path)}
    sc = logged_scenes(rmap, MapRef.for_file(path, rmap.name), list(tracks.values()))[0]
    past = sc.past_agents
    assert past.num_frames == 4 and past.num_agents > 0
    times = sc.meta["t0"] - 0.5 * np.arange(4)
    for j, aid in enumerate(past.ids):
        p, _, ok = track_states(tracks[aid], times)
        np.testing.assert_array_equal(past.valid[:, j], ok)
        np.testing.assert_allclose(past.poses[ok, j], p[ok], atol=1e-9)
