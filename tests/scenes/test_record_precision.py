"""What a scene dataset keeps of a scene's floats: written with ``exact_floats`` (what recorded-dataset sources such as
NAVSIM's write, manifest ``floats: exact``) every scene reads back bit for bit; by default (``geovla scenes build``,
``floats: rounded``) poses keep 0.1 mm / 1e-4 rad and velocities, sizes and the route 1 mm, so a seeded build writes
the same bytes. A dataset written before the field existed reads as rounded."""

import dataclasses
import json

import numpy as np
import pytest

from geovla_core.scenes.camera import CameraConfig
from geovla_core.scenes.dataset import DatasetWriter, SceneDataset, record_to_scene

from .test_generated import REL, _gen

IMAGE = np.zeros((8, 16, 3), np.uint8)


def _arrays(sc) -> dict[str, np.ndarray]:
    return {"ego_pose": sc.ego_pose, "history": sc.history, "expert": sc.expert.poses,
            "ego_state": np.array([sc.ego_state.velocity, sc.ego_state.acceleration], dtype=np.float64),
            "agents.poses": sc.agents.poses, "agents.velocity": sc.agents.velocity, "agents.sizes": sc.agents.sizes,
            "agents.valid": sc.agents.valid, "past.poses": sc.past_agents.poses,
            "past.velocity": sc.past_agents.velocity, "route": sc.route.centerline}


def _write(root, *scenes, exact=False):
    with DatasetWriter(root, CameraConfig(height=8, width=16), exact_floats=exact) as w:
        for sc in scenes:
            w.add(sc.with_image(IMAGE))
    return SceneDataset(root, load_images=False)


@pytest.fixture(scope="module")
def scenes(load):
    gen = _gen(load(REL), 7)
    # the same content as a recorded scene; its floats are full-precision results, none of them round
    logged = dataclasses.replace(gen, token="logged-7", kind="logged", meta={**gen.meta, "source": "test"})
    assert np.abs(gen.agents.poses - gen.agents.poses.round(4)).max() > 0
    return gen, logged


def test_an_exact_dataset_reads_back_bit_for_bit(scenes, tmp_path):
    _, logged = scenes
    ds = _write(tmp_path / "ds", logged, exact=True)
    assert ds.exact_floats and ds.manifest["floats"] == "exact"
    back = ds.scene(0)
    for name, want in _arrays(logged).items():
        got = _arrays(back)[name]
        assert got.dtype == want.dtype and np.array_equal(got, want), name
    assert back.meta == logged.meta and back.route.lane_ids == logged.route.lane_ids


def test_by_default_a_dataset_keeps_the_rounding(scenes, tmp_path):
    gen, logged = scenes
    rec = gen.to_record(None)
    assert rec["agents"]["poses"] == gen.agents.poses.round(4).tolist()
    assert rec["route"]["centerline"] == gen.route.centerline.round(3).tolist()
    assert logged.to_record(None)["agents"] == rec["agents"]  # whatever the scene's kind
    ds = _write(tmp_path / "ds", gen)
    assert not ds.exact_floats and ds.manifest["floats"] == "rounded"
    back = ds.scene(0)
    np.testing.assert_allclose(back.agents.poses, gen.agents.poses, rtol=0, atol=5e-5)
    assert not np.array_equal(back.agents.poses, gen.agents.poses)
    # exact=True stores any scene losslessly
    exact = record_to_scene(json.loads(json.dumps(gen.to_record(None, exact=True))), "t:1", load_image=False)
    assert all(np.array_equal(_arrays(exact)[k], v) for k, v in _arrays(gen).items())


def test_a_dataset_written_before_the_floats_field_reads_as_rounded(scenes, tmp_path):
    gen, logged = scenes
    root = tmp_path / "ds"
    _write(root, gen, logged, exact=True)
    mpath = root / "manifest.json"
    manifest = json.loads(mpath.read_text())
    del manifest["floats"]
    mpath.write_text(json.dumps(manifest))
    ds = SceneDataset(root, load_images=False)
    assert not ds.exact_floats and [ds.scene(i).token for i in range(2)] == [gen.token, "logged-7"]
