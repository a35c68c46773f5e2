"""``--executor ray`` on a local Ray instance started here: results byte-identical to the local executor.

Ray is installed by ``scripts/install.sh`` (the ``geovla-core[ray]`` extra), so this runs in CI; one Ray
instance (2 CPUs) serves every test of the module (``ray.init`` takes a few seconds).
"""

from __future__ import annotations

import dataclasses
import gzip
import json
from pathlib import Path

import pytest
import ray

from geovla_core.executors import RayExecutor
from geovla_core.scoring import PDMScorer, scene_from_dict

FIXTURES = Path(__file__).resolve().parent / "data" / "navsim-fixtures" / "scenes.jsonl.gz"


@pytest.fixture(scope="module")
def ray_instance():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield
    finally:
        ray.shutdown()


def _scenes(n: int):
    with gzip.open(FIXTURES, "rt", encoding="utf-8") as f:
        base = [scene_from_dict(json.loads(line)["scene"]) for line in f if line.strip()]
    scenes = [dataclasses.replace(base[i % len(base)], token=f"{base[i % len(base)].token}#{i}") for i in range(n)]
    preds = {s.token: {"poses": s.agent_trajectory.tolist(), "interval_length": 0.5} for s in scenes}
    preds[scenes[7].token] = {"poses": [[1e200, 1e200, 0.0]] * 8, "interval_length": 0.5}  # one invalid scene
    del preds[scenes[11].token]  # and one missing
    return scenes, preds


def test_scoring_on_ray_is_byte_identical_to_local(ray_instance, tmp_path):
    scenes, preds = _scenes(90)
    local = PDMScorer(chunk_size=16).score(scenes, preds)
    with PDMScorer(chunk_size=16, executor=RayExecutor()) as scorer:
        on_ray = scorer.score(scenes, preds)
        again = scorer.score(scenes, preds)  # the executor serves more than one call
    local.to_csv(tmp_path / "local.csv")
    on_ray.to_csv(tmp_path / "ray.csv")
    again.to_csv(tmp_path / "again.csv")
    assert (tmp_path / "local.csv").read_bytes() == (tmp_path / "ray.csv").read_bytes() == (tmp_path / "again.csv").read_bytes()
    assert local.summary()["n_invalid"] == 2
    assert json.dumps(local.summary(), sort_keys=True) == json.dumps(on_ray.summary(), sort_keys=True)
    assert ray.is_initialized()  # an executor that did not start Ray leaves it running


def _tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_scene_build_on_ray_is_byte_identical_to_local(ray_instance, tmp_path):
    from geovla_core.scenes.build import BuildConfig, build_dataset, bundled_map_files
    from geovla_core.scenes.camera import CameraConfig

    maps = [p for p in bundled_map_files() if p.suffix == ".xml"][:1] + [p for p in bundled_map_files() if p.suffix == ".xodr"][:1]
    cfg = dict(maps=maps, n=30, seed=5, camera=CameraConfig(height=32, width=64, supersample=1))
    build_dataset(BuildConfig(**cfg), tmp_path / "local")
    build_dataset(BuildConfig(**cfg, executor="ray", workers=2), tmp_path / "ray")
    local, on_ray = _tree_bytes(tmp_path / "local"), _tree_bytes(tmp_path / "ray")
    assert len(local) > 10 and local == on_ray


def test_geo_qa_build_on_ray_is_byte_identical_to_local(ray_instance, tmp_path):
    from geovla_core.qa.build import build_from_scene_dataset
    from geovla_core.scenes.build import BuildConfig, build_dataset, bundled_map_files
    from geovla_core.scenes.camera import CameraConfig

    maps = [p for p in bundled_map_files() if p.suffix == ".xml"][:2]
    build_dataset(BuildConfig(maps=maps, n=20, seed=3, camera=CameraConfig(height=24, width=48, supersample=1)),
                  tmp_path / "scenes")
    for kind in ("static", "dynamic"):
        build_from_scene_dataset(tmp_path / "scenes", tmp_path / f"local-{kind}", 30, kind=kind, seed=1)
        build_from_scene_dataset(tmp_path / "scenes", tmp_path / f"ray-{kind}", 30, kind=kind, seed=1,
                                 executor="ray", workers=2)
        local, on_ray = _tree_bytes(tmp_path / f"local-{kind}"), _tree_bytes(tmp_path / f"ray-{kind}")
        assert len(local) > 5 and local == on_ray
    # a bad record on a Ray worker is the one-line error it is locally, not Ray's wrapped traceback
    from geovla_core.errors import DatasetError

    lines = (tmp_path / "scenes" / "scenes.jsonl").read_text().splitlines()
    rec = json.loads(lines[3])
    rec["ego_pose"] = "here"
    (tmp_path / "scenes" / "scenes.jsonl").write_text("\n".join([*lines[:3], json.dumps(rec), *lines[4:]]) + "\n")
    with pytest.raises(DatasetError) as err:
        build_from_scene_dataset(tmp_path / "scenes", tmp_path / "bad", 10, executor="ray", workers=2)
    assert "scenes.jsonl:4: field 'ego_pose'" in str(err.value) and "Traceback" not in str(err.value)
