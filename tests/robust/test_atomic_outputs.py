"""Issue 18 items 1-2: every writer (scene datasets, Geo-QA incl. map_qa_images, feature caches, result
files) makes its output readable only when complete, and --overwrite leaves nothing of the old content."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from geovla_core.atomic import INCOMPLETE, atomic_dir
from geovla_core.cli.main import main
from geovla_core.errors import DatasetError, OutputError
from geovla_core.scenes.dataset import SceneDataset
from geovla_core.scenes.scene import bundled_maps_dir

MAP = str(bundled_maps_dir() / "opendrive" / "simple_4way_intersection.xodr")


def _build(out, n, *extra):
    return main(["scenes", "build", "--maps", MAP, "--out", str(out), "--n", str(n), "--no-logged",
                 "--size", "16x32", *extra])


def _siblings(path):
    return sorted(p.name for p in path.parent.iterdir() if p.name.startswith(f".{path.name}."))


@pytest.fixture(scope="module")
def scenes6(tmp_path_factory):
    out = tmp_path_factory.mktemp("s") / "scenes"
    assert _build(out, 6) == 0
    return out


@pytest.mark.parametrize("exc", [RuntimeError("disk full"), KeyboardInterrupt()])
def test_interrupted_scene_build_leaves_no_dataset(tmp_path, monkeypatch, exc):
    from geovla_core.scenes import dataset as ds_mod

    real_add = ds_mod.DatasetWriter.add
    calls = {"n": 0}

    def add(self, scene):
        calls["n"] += 1
        if calls["n"] == 3:
            raise exc
        real_add(self, scene)

    monkeypatch.setattr(ds_mod.DatasetWriter, "add", add)
    out = tmp_path / "scenes"
    if isinstance(exc, KeyboardInterrupt):
        assert _build(out, 6) == 130
    else:
        with pytest.raises(RuntimeError):  # a bug, not a user error: it keeps its traceback
            _build(out, 6)
    assert not out.exists() and _siblings(out) == []
    with pytest.raises(DatasetError, match="not a scene dataset"):
        SceneDataset(out)


def test_interrupted_overwrite_keeps_the_old_dataset(scenes6, tmp_path, monkeypatch):
    import shutil

    from geovla_core.scenes import dataset as ds_mod

    out = tmp_path / "scenes"
    shutil.copytree(scenes6, out)
    before = (out / "scenes.jsonl").read_bytes()

    def add(self, scene):
        raise KeyboardInterrupt

    monkeypatch.setattr(ds_mod.DatasetWriter, "add", add)
    assert _build(out, 3, "--overwrite") == 130
    assert (out / "scenes.jsonl").read_bytes() == before and len(SceneDataset(out)) == 6
    assert _siblings(out) == []


def test_overwrite_with_fewer_scenes_removes_old_files(scenes6, tmp_path):
    import shutil

    out = tmp_path / "scenes"
    shutil.copytree(scenes6, out)
    (out / "front" / "stale.png").write_bytes(b"x")
    assert _build(out, 6) == 1  # refused without --overwrite
    assert _build(out, 2, "--overwrite") == 0
    assert len(SceneDataset(out)) == 2 and len(list((out / "front").iterdir())) == 2
    assert _siblings(out) == []


def test_overwrite_never_replaces_a_foreign_folder(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    assert _build(tmp_path, 2, "--overwrite") == 1
    assert "holds other files" in capsys.readouterr().err and (tmp_path / "notes.txt").exists()


def test_readers_refuse_an_incomplete_output(scenes6, tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with atomic_dir(tmp_path / "x", what="scene dataset") as tmp:
            import shutil

            shutil.copytree(scenes6, tmp, dirs_exist_ok=True)
            partial = tmp_path / "copy"
            shutil.copytree(tmp, partial)  # what a SIGKILL would leave: the marker is still there
            raise KeyboardInterrupt
    assert (partial / INCOMPLETE).exists()
    with pytest.raises(DatasetError, match="incomplete scene dataset"):
        SceneDataset(partial)


def test_failed_qa_build_leaves_no_partial_images(scenes6, tmp_path, monkeypatch, capsys):
    from geovla_core.qa import build as qa_build

    real = qa_build.encode_jpeg
    calls = {"n": 0}

    def encode(token, image):
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError("No space left on device")
        return real(token, image)

    monkeypatch.setattr(qa_build, "encode_jpeg", encode)
    out = tmp_path / "qa"
    assert main(["qa", "build", "--scenes", str(scenes6), "--out", str(out), "--n", "20", "--split", "all"]) == 1
    assert "No space left on device" in capsys.readouterr().err
    assert not out.exists() and _siblings(out) == []


def test_qa_overwrite_with_fewer_records_removes_old_images(scenes6, tmp_path):
    from geovla_core.qa.records import read_records

    out = tmp_path / "qa"
    args = ["qa", "build", "--scenes", str(scenes6), "--out", str(out), "--split", "all"]
    assert main([*args, "--n", "40"]) == 0
    assert main([*args, "--n", "5"]) == 1  # refused without --overwrite
    assert main([*args, "--n", "5", "--overwrite"]) == 0
    recs = read_records(out)
    assert len(recs) == 5
    assert sorted(p.name for p in (out / "map_qa_images").iterdir()) == sorted({r.image.split("/")[-1] for r in recs})


def test_interrupted_feature_cache_keeps_the_previous_one(tmp_path):
    from geovla_core.planner import BackboneOutput
    from geovla_core.recipe.feature_cache import FeatureCache, build_feature_cache

    def batches(n, fail_at=None):
        for i in range(n):
            if i == fail_at:
                raise KeyboardInterrupt
            yield [i], BackboneOutput(torch.full((1, 2, 4), float(i)), torch.ones(1, 2, dtype=torch.long))

    root = tmp_path / "cache"
    build_feature_cache(root, batches(3), 3, 4, "k1")
    with pytest.raises(KeyboardInterrupt):
        build_feature_cache(root, batches(5, fail_at=4), 5, 4, "k2")
    cache = FeatureCache(root)
    assert cache.key == "k1" and len(cache) == 3 and _siblings(root) == []
    np.testing.assert_array_equal(cache.get([2]).hidden_states.numpy(), np.full((1, 2, 4), 2.0))


def test_failed_csv_write_keeps_the_old_file(tmp_path, monkeypatch):
    import csv

    from geovla_core.scoring.results import PDMSResult, SceneScore

    path = tmp_path / "out.csv"
    path.write_text("old\n")

    def boom(self, rows):
        raise KeyboardInterrupt

    monkeypatch.setattr(csv.DictWriter, "writerows", boom)
    with pytest.raises(KeyboardInterrupt):
        PDMSResult([SceneScore.invalid("a", "x")]).to_csv(path)
    assert path.read_text() == "old\n" and _siblings(path) == []


def test_output_errors_are_one_line(tmp_path):
    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(OutputError, match="not a directory"):
        with atomic_dir(f, what="scene dataset"):
            pass
    assert json.dumps  # keep the import used
