"""Geo-QA builds from a scene dataset on workers: the same bytes as the in-memory build and as the
implementation before the per-scene phase was split out (scan, then draw)."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest

from geovla_core.errors import ConfigError, DatasetError
from geovla_core.qa.build import build_dataset, build_from_scene_dataset
from geovla_core.qa.sources import scenes_from_dataset

def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _digest(root: Path, name: str) -> str:
    return hashlib.sha256((root / name).read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    from geovla_core.scenes.build import BuildConfig, bundled_map_files
    from geovla_core.scenes.build import build_dataset as build_scenes
    from geovla_core.scenes.camera import CameraConfig

    maps = [p for p in bundled_map_files() if p.suffix == ".xml"][:2] + [p for p in bundled_map_files() if p.suffix == ".xodr"][:2]
    out = tmp_path_factory.mktemp("qa-scenes") / "scenes"
    build_scenes(BuildConfig(maps=maps, n=40, seed=2, camera=CameraConfig(height=24, width=48, supersample=1)), out)
    return out


# sha256 of geo_qa.jsonl and build_info.json from the hand-built scenes of conftest.py, written by the
# implementation before the build was split into scan and draw (main at 2cee510); images are left out
# (their JPEG bytes follow the Pillow version)
@pytest.mark.parametrize(("kind", "n", "seed", "jsonl", "info"), [
    ("static", 50, 3, "0f8c343e44a2ad1909bb2452af76903f2c073dacd2f8c55219709f207dd00a44",
     "8847b5f573692f2076695684cc57c4b77a6fba7d890d64f6d03d4bdec631f2ce"),
    ("dynamic", 20, 0, "abfc7fb4c0fc17a211ca05d55c0baabf5b6ebfa3ed2701c0601e01b622739c07",
     "03e8743d37d0e4a82b23fcbb80b7b4f9c6c1e01c4fddac3ecf792c0a87004587"),
])
def test_in_memory_build_is_byte_identical_to_the_previous_implementation(tmp_path, scenes, kind, n, seed, jsonl, info):
    build_dataset(list(scenes.values()), tmp_path / "qa", n, kind=kind, seed=seed)
    assert (_digest(tmp_path / "qa", "geo_qa.jsonl"), _digest(tmp_path / "qa", "build_info.json")) == (jsonl, info)


@pytest.mark.parametrize("kind", ["static", "dynamic"])
def test_scene_dataset_build_on_workers_equals_the_in_memory_build(scene_dir, tmp_path, kind):
    build_dataset(scenes_from_dataset(scene_dir), tmp_path / "memory", 60, kind=kind, seed=4)
    build_from_scene_dataset(scene_dir, tmp_path / "one", 60, kind=kind, seed=4)
    build_from_scene_dataset(scene_dir, tmp_path / "two", 60, kind=kind, seed=4, workers=2)
    memory = _tree(tmp_path / "memory")
    assert len(memory) > 10 and memory == _tree(tmp_path / "one") == _tree(tmp_path / "two")
    info = json.loads((tmp_path / "two" / "build_info.json").read_text())
    assert sum(info["counts"].values()) == 60 and len(set(info["counts"].values())) == 1


def test_limit_and_split_match_the_in_memory_build(scene_dir, tmp_path):
    build_dataset(scenes_from_dataset(scene_dir, split=None, limit=25), tmp_path / "a", 30, seed=1)
    build_from_scene_dataset(scene_dir, tmp_path / "b", 30, split=None, limit=25, seed=1, workers=2)
    assert _tree(tmp_path / "a") == _tree(tmp_path / "b")


def test_a_plugin_generator_that_reads_the_scene_itself(scene_dir, tmp_path):
    from geovla_core import hookimpl
    from geovla_core.plugins import register_plugin, unregister_plugin
    from geovla_core.qa.records import QAPair

    class Heading:  # not a QAGenerator: it reads the scene, so the draw needs the scene, not its facts
        category, kind = "heading", "static"

        def generate(self, scene, rng):
            deg = round(float(scene.pose[2]) * 57.29578 + float(rng.uniform(0, 1e-6)), 1)
            return QAPair(f"Which way does the ego vehicle face ({rng.integers(3)})?", f"It faces {deg} degrees.", {})

    class Plugin:
        @hookimpl
        def geovla_register_qa_generators(self, register):
            register("heading", Heading())

    name = register_plugin(Plugin(), "heading-plugin")
    try:
        gens = ["lane", "heading"]
        build_dataset(scenes_from_dataset(scene_dir), tmp_path / "a", 30, seed=2, generators=gens)
        build_from_scene_dataset(scene_dir, tmp_path / "b", 30, seed=2, generators=gens, workers=2)
    finally:
        unregister_plugin(name)
    assert _tree(tmp_path / "a") == _tree(tmp_path / "b")
    assert json.loads((tmp_path / "b" / "build_info.json").read_text())["counts"] == {"lane": 15, "heading": 15}


def _break_ego_pose(scenes_dir: Path, index: int) -> None:
    """Makes record ``index`` (0-based) of a scene dataset's scenes.jsonl have an unreadable ego pose."""
    lines = (scenes_dir / "scenes.jsonl").read_text().splitlines()
    rec = json.loads(lines[index])
    rec["ego_pose"] = "here"
    lines[index] = json.dumps(rec)
    (scenes_dir / "scenes.jsonl").write_text("\n".join(lines) + "\n")


def test_a_bad_record_on_a_worker_names_its_line(scene_dir, tmp_path):
    bad = tmp_path / "scenes"
    shutil.copytree(scene_dir, bad)
    _break_ego_pose(bad, 30)
    with pytest.raises(DatasetError, match=r"scenes\.jsonl:31: field 'ego_pose'"):
        build_from_scene_dataset(bad, tmp_path / "qa", 20, workers=2)
    assert [p.name for p in tmp_path.iterdir()] == ["scenes"]  # no dataset, no partial sibling


def test_the_progress_bar_is_closed_when_a_worker_fails(scene_dir, tmp_path):
    bad = tmp_path / "scenes"
    shutil.copytree(scene_dir, bad)
    _break_ego_pose(bad, 30)
    bars = []

    class Bar:
        def __init__(self, **kw):
            self.closed = False
            bars.append(self)

        def update(self, k):
            pass

        def close(self):
            self.closed = True

    with pytest.raises(DatasetError):
        build_from_scene_dataset(bad, tmp_path / "qa", 20, workers=2, progress=Bar)
    assert bars and all(b.closed for b in bars)  # the CLI's error line then starts on its own line


def test_a_dataset_rebuilt_at_the_same_path_is_read_again(scene_dir, tmp_path):
    ds = tmp_path / "scenes"
    shutil.copytree(scene_dir, ds)
    build_from_scene_dataset(ds, tmp_path / "a", 20)  # opens (and keeps) the dataset in this process
    _break_ego_pose(ds, 5)
    for workers in (1, 2):
        with pytest.raises(DatasetError, match=r"scenes\.jsonl:6: field 'ego_pose'"):
            build_from_scene_dataset(ds, tmp_path / "b", 20, workers=workers)


def test_the_cli_runs_on_workers(scene_dir, tmp_path, capsys):
    from geovla_core.cli.main import main

    args = ["qa", "build", "--scenes", str(scene_dir), "--n", "25", "--kind", "dynamic", "--seed", "5"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b"), "--workers", "2"]) == 0
    assert "wrote 25 dynamic Geo-QA records" in capsys.readouterr().out
    assert _tree(tmp_path / "a") == _tree(tmp_path / "b")
    assert main([*args, "--out", str(tmp_path / "c"), "--workers", "0"]) == 1
    assert "--workers must be >= 1" in capsys.readouterr().err


def test_auto_workers_follow_the_cpus_and_the_build_size():
    from geovla_core.qa.build import SCENES_PER_WORKER, auto_workers

    assert auto_workers(0, cpus=8) == auto_workers(SCENES_PER_WORKER - 1, cpus=8) == 1  # tiny: in process
    assert auto_workers(2 * SCENES_PER_WORKER, cpus=8) == 2
    assert auto_workers(100 * SCENES_PER_WORKER, cpus=8) == 8
    assert auto_workers(100 * SCENES_PER_WORKER, cpus=1) == 1


def test_the_cli_default_runs_on_automatic_workers_with_the_same_bytes(scene_dir, tmp_path, capsys, monkeypatch):
    import geovla_core.qa.build as build
    from geovla_core.cli.main import main

    args = ["qa", "build", "--scenes", str(scene_dir), "--n", "30", "--seed", "6"]
    assert main([*args, "--out", str(tmp_path / "one"), "--workers", "1"]) == 0
    assert "workers)" not in capsys.readouterr().out
    monkeypatch.setattr(build, "SCENES_PER_WORKER", 10)  # the 40 fixture scenes: auto picks 2 of 2 CPUs
    monkeypatch.setattr(build, "available_cpus", lambda: 2)
    assert main([*args, "--out", str(tmp_path / "auto")]) == 0
    assert "(2 workers)" in capsys.readouterr().out
    assert _tree(tmp_path / "auto") == _tree(tmp_path / "one")
    with pytest.raises(SystemExit) as exit_:  # argparse: the usage and one line
        main([*args, "--out", str(tmp_path / "x"), "--workers", "many"])
    assert exit_.value.code == 2
    assert "expected a number or 'auto', got 'many'" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="positive integer or 'auto'"):
        build.build_from_scene_dataset(scene_dir, tmp_path / "y", 10, workers="all")
