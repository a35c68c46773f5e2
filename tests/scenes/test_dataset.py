"""Dataset on disk: build a few scenes, read them back lazily, reject broken datasets clearly."""

import json
import shutil

import numpy as np
import pytest

from geovla_core.errors import DatasetError
from geovla_core.scenes.build import BuildConfig, build_dataset
from geovla_core.scenes.camera import CameraConfig
from geovla_core.scenes.dataset import SceneDataset
from geovla_core.types import NAVSIM_FUTURE_POSES, PlanningInput, Trajectory

from .conftest import map_path

MAPS = [map_path("commonroad/ZAM_Tutorial-1_1_T-1.xml"), map_path("opendrive/simple_4way_intersection.xodr")]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("scenes")
    cfg = BuildConfig(maps=MAPS, n=6, seed=3, holdout=["simple_4way_intersection"],
                      camera=CameraConfig(height=32, width=64, supersample=1))
    manifest = build_dataset(cfg, root)
    return root, manifest


def test_manifest_counts_and_split(dataset):
    root, manifest = dataset
    assert manifest["num_scenes"] == 6
    assert manifest["counts"]["kind"] == {"generated": 6}  # ZAM's single logged car is too short to be an ego
    assert sum(manifest["counts"]["command"].values()) == 6
    assert manifest["counts"]["map"] == {"ZAM_Tutorial-1_1_T-1": 3, "simple_4way_intersection": 3}
    assert manifest["holdout_maps"] == ["simple_4way_intersection"]
    on_disk = json.loads((root / "manifest.json").read_text())
    assert on_disk["counts"] == manifest["counts"]
    assert len(SceneDataset(root, split="train")) == 3 and len(SceneDataset(root, split="holdout")) == 3


def test_loader_returns_planning_input_expert_and_scorer_fields(dataset):
    root, _ = dataset
    ds = SceneDataset(root)
    assert len(ds) == 6
    sample = ds[4]
    assert isinstance(sample.input, PlanningInput) and sample.input.image.shape == (32, 64, 3)
    assert sample.input.history.shape == (4, 3)
    assert isinstance(sample.expert, Trajectory) and sample.expert.num_poses == NAVSIM_FUTURE_POSES
    sc = sample.scene
    assert sc.ego_pose.shape == (3,) and sc.agents.num_frames == 51
    assert sc.route is not None and sc.route.centerline.shape[1] == 2
    rmap = sc.load_map()  # the map reference loads (Geo-QA and the scorer need it)
    assert rmap.name == sc.map_ref.name and all(i in rmap.lanes for i in sc.route.lane_ids)
    # the on-disk image is the one that was rendered, and records round-trip
    again = SceneDataset(root).scene(4)
    np.testing.assert_array_equal(again.image, sample.input.image)
    np.testing.assert_allclose(again.expert.poses, sample.expert.poses)
    assert ds.scene(0, load_image=False).image is None


def test_build_is_deterministic(dataset, tmp_path):
    root, _ = dataset
    cfg = BuildConfig(maps=MAPS, n=6, seed=3, holdout=["simple_4way_intersection"],
                      camera=CameraConfig(height=32, width=64, supersample=1), workers=1)
    build_dataset(cfg, tmp_path / "again")
    assert (tmp_path / "again" / "scenes.jsonl").read_bytes() == (root / "scenes.jsonl").read_bytes()


def _copy(dataset, tmp_path):
    root, _ = dataset
    dst = tmp_path / "copy"
    shutil.copytree(root, dst)
    return dst


def _edit_line(path, index, fn):
    lines = path.read_text().splitlines()
    rec = json.loads(lines[index])
    fn(rec)
    lines[index] = json.dumps(rec)
    path.write_text("\n".join(lines) + "\n")


def test_missing_image_is_named(dataset, tmp_path):
    root = _copy(dataset, tmp_path)
    rec = json.loads((root / "scenes.jsonl").read_text().splitlines()[2])
    (root / rec["image"]).unlink()
    with pytest.raises(DatasetError, match=r"scenes\.jsonl:3: field 'image': missing image file .*\.png"):
        SceneDataset(root)[2]


def test_wrong_shape_names_line_and_field(dataset, tmp_path):
    root = _copy(dataset, tmp_path)
    _edit_line(root / "scenes.jsonl", 1, lambda r: r.update(history=r["history"][:3]))
    with pytest.raises(DatasetError, match=r"scenes\.jsonl:2: field 'scene'.*history.*\(4, 3\)"):
        SceneDataset(root)[1]
    _edit_line(root / "scenes.jsonl", 0, lambda r: r["expert"].update(poses=[[0, 0]] * 8))
    with pytest.raises(DatasetError, match=r"scenes\.jsonl:1: field 'expert'"):
        SceneDataset(root)[0]


def test_paths_escaping_the_root_are_refused(dataset, tmp_path):
    root = _copy(dataset, tmp_path)
    _edit_line(root / "scenes.jsonl", 0, lambda r: r.update(image="../outside.png"))
    with pytest.raises(DatasetError, match="escapes the dataset root"):
        SceneDataset(root)[0]


def test_broken_json_and_count_mismatch(dataset, tmp_path):
    root = _copy(dataset, tmp_path)
    lines = (root / "scenes.jsonl").read_text().splitlines()
    lines[3] = lines[3][:50]
    (root / "scenes.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError, match=r"scenes\.jsonl:4: invalid JSON"):
        SceneDataset(root)[3]
    (root / "scenes.jsonl").write_text("\n".join(lines[:4]) + "\n")
    with pytest.raises(DatasetError, match="lists 6 scenes but scenes.jsonl has 4"):
        SceneDataset(root)
