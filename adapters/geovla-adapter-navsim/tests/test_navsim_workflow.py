"""The README's "Use it on NAVSIM" workflow end to end, at toy size, on NAVSIM-format data: OpenScene logs,
CAM_F0 blobs and a nuPlan map (navsim-raw-b, copied into geovla-plugin-nuplan's tests) -> scenes -> Geo-QA ->
stage 1 + stage 2 -> plan -> ``geovla evaluate --metric-cache`` on the metric cache NAVSIM's own
``run_metric_caching`` made from the same logs -> a submission pickle that scores the same."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from geovla_adapter_navsim.cli import main as navsim_main
from geovla_adapter_navsim.submission import read_submission
from geovla_core.cli.main import main as geovla_main

ROOT = Path(__file__).resolve().parents[3]
RAW = ROOT / "plugins" / "geovla-plugin-nuplan" / "tests" / "data" / "navsim-raw-b"
CACHE = Path(__file__).resolve().parent / "data" / "real-caches" / "navsim-raw-b" / "metric_cache"


def _navsim_agent_input(frames: list[dict], blobs: Path):
    """NAVSIM v1.1's ``AgentInput.from_scene_dict_list`` for 4 history frames with CAM_F0 on the current one:
    global poses (translation, pyquaternion yaw) to the current frame as float32, dynamic state as float32."""
    import math

    import numpy as np
    from PIL import Image

    from geovla_adapter_navsim.conversions import relative_poses
    from geovla_adapter_navsim.testing import AgentInput, Cameras, EgoStatus

    poses = []
    for f in frames:
        w, x, y, z = (float(v) for v in f["ego2global_rotation"])
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))  # pyquaternion yaw_pitch_roll[0]
        poses.append([f["ego2global_translation"][0], f["ego2global_translation"][1], yaw])
    local = relative_poses(poses[-1], np.array(poses, dtype=np.float64))
    statuses = [EgoStatus(local[i].astype(np.float32), np.array(f["ego_dynamic_state"][:2], dtype=np.float32),
                          np.array(f["ego_dynamic_state"][2:], dtype=np.float32), f["driving_command"])
                for i, f in enumerate(frames)]
    cams = [Cameras() for _ in frames]
    cams[-1].cam_f0.image = np.array(Image.open(blobs / frames[-1]["cams"]["CAM_F0"]["data_path"]))
    return AgentInput(statuses, cams, [None] * len(frames))


def _agent_inputs_match_the_scenes(scenes: Path) -> None:
    """What the NAVSIM agent hands the planner equals what geovla's own scenes hand it."""
    import numpy as np

    from geovla_adapter_navsim.conversions import agent_input_to_planning_input
    from geovla_core.io import BUILTIN_GLOBALS, NUMPY_GLOBALS, safe_load
    from geovla_core.scenes.dataset import SceneDataset

    ds = SceneDataset(scenes)
    ref = {x.input.token: x.input for x in (ds[i] for i in range(len(ds)))}
    logs = sorted((RAW / "navsim_logs" / "synthetic").glob("*.pkl"))
    assert len(logs) == len(ref) == 20
    for log in logs:
        frames = safe_load(log, {**NUMPY_GLOBALS, **BUILTIN_GLOBALS})
        ours = agent_input_to_planning_input(_navsim_agent_input(frames[:4], RAW / "sensor_blobs" / "synthetic"))
        want = ref[frames[3]["token"]]
        assert np.array_equal(ours.image, want.image) and ours.command == want.command, log.name
        # the scene dataset stores history and ego state with 4 decimals
        np.testing.assert_allclose(ours.history, want.history, atol=1e-4)
        np.testing.assert_allclose(ours.ego_state.velocity, want.ego_state.velocity, atol=1e-4)
        np.testing.assert_allclose(ours.ego_state.acceleration, want.ego_state.acceleration, atol=1e-4)


@pytest.mark.slow
def test_navsim_workflow_from_logs_to_submission(tmp_path: Path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    tokens = sorted(p.parent.name for p in CACHE.glob("*/*/*/metric_cache.pkl"))
    Path("tokens.txt").write_text("\n".join(tokens) + "\n")
    assert geovla_main(["scenes", "build", "--source", "navsim", "--data", str(RAW), "--maps", str(RAW / "maps"),
                        "--split", "synthetic", "--tokens", "tokens.txt", "--out", "scenes"]) == 0
    _agent_inputs_match_the_scenes(Path("scenes"))
    assert geovla_main(["qa", "build", "--scenes", "scenes", "--out", "geoqa", "--n", "50", "--kind", "static"]) == 0
    capsys.readouterr()
    assert geovla_main(["finetune", str(ROOT / "geovla_core" / "configs" / "finetune_tiny.yaml"), "geo=true",
                        "data.qa=geoqa", "data.scenes=scenes", "planner.name=dynvla", "finetune.epochs=1",
                        "pretrain.max_steps=2", "finetune.progress=false", "output_dir=run"]) == 0
    planner = json.loads(capsys.readouterr().out)["planner_dir"]
    assert geovla_main(["plan", "--planner", planner, "--scene", "scenes", "--all", "-o", "navtest.jsonl"]) == 0
    assert geovla_main(["evaluate", "--metric-cache", str(CACHE), "--predictions", "navtest.jsonl",
                        "--csv", "scores.csv"]) == 0
    rows = list(csv.DictReader(open("scores.csv")))
    assert sorted(r["token"] for r in rows) == tokens and all(r["valid"] == "1" for r in rows)
    assert navsim_main(["submission", "navtest.jsonl", "-o", "submission.pkl", "--team-name", "t"]) == 0
    assert sorted(read_submission("submission.pkl")) == tokens
    assert geovla_main(["evaluate", "--metric-cache", str(CACHE), "--predictions", "submission.pkl",
                        "--csv", "scores_pkl.csv"]) == 0
    again = {r["token"]: r["score"] for r in csv.DictReader(open("scores_pkl.csv"))}
    assert all(float(again[r["token"]]) == pytest.approx(float(r["score"]), abs=1e-6) for r in rows)
