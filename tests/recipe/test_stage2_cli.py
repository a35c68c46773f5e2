"""``geovla finetune`` then ``geovla plan`` on a few generated scenes, with a planner registered in-process."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from safetensors.torch import save_file

from geovla_core.cli.main import main

sys.path.insert(0, str(Path(__file__).parent))
from _cli_planner import planner_factory, registered_planner, sibling, simple_scenes  # noqa: E402

NAME = "stage2-cli-test"
build = planner_factory(NAME, sibling("test_stage2.py", "_stage2_parts").Decoder)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    return simple_scenes(tmp_path_factory.mktemp("scenes"), n=6)


@pytest.fixture
def registered():
    with registered_planner(NAME, build):
        yield


def test_finetune_then_plan_from_the_command_line(scenes, registered, tmp_path, capsys):
    config = tmp_path / "ft.yaml"
    config.write_text(f"planner:\n  name: {NAME}\n  config: {{}}\ndata:\n  scenes: null\n  split: train\n"
                      "finetune:\n  epochs: 3\n  batch_size: 4\n  progress: false\n  cache:\n    enabled: true\n")
    rc = main(["finetune", str(config), f"data.scenes={scenes}", f"output_dir={tmp_path / 'run'}"])
    summary = json.loads(capsys.readouterr().out)
    assert rc == 0 and summary["scenes"] == 6 and summary["steps"] == 6 and summary["cache_bytes"] > 0
    planner_dir = summary["planner_dir"]
    assert Path(planner_dir, "geovla_planner.json").is_file()

    assert main(["plan", "--planner", planner_dir, "--scene", str(scenes), "--index", "2"]) == 0
    one = json.loads(capsys.readouterr().out)
    assert len(one["trajectory"]["poses"]) == 8 and one["trajectory"]["interval_length"] == 0.5 and one["token"]
    assert main(["plan", "--planner", planner_dir, "--scene", str(scenes), "--all", "-o", str(tmp_path / "all.json")]) == 0
    assert len(json.loads((tmp_path / "all.json").read_text())) == 6
    # a .jsonl output is a predictions file geovla evaluate scores (every scene, none invalid)
    assert main(["plan", "--planner", planner_dir, "--scene", str(scenes), "--all", "-o", str(tmp_path / "p.jsonl")]) == 0
    capsys.readouterr()
    assert main(["evaluate", "--scenes", str(scenes), "--predictions", str(tmp_path / "p.jsonl"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n_valid"] == 6

    Image.fromarray(np.zeros((32, 64, 3), np.uint8)).save(tmp_path / "front.png")
    (tmp_path / "in.json").write_text(json.dumps({"image": "front.png", "history": [[0, 0, 0]] * 4,
                                                  "ego_state": {"velocity": [5, 0]}, "command": "left"}))
    assert main(["plan", "--planner", planner_dir, "--input", str(tmp_path / "in.json")]) == 0
    assert len(json.loads(capsys.readouterr().out)["trajectory"]["poses"]) == 8


def test_cli_errors_are_one_sentence(tmp_path, capsys, registered):
    assert main(["plan", "--planner", str(tmp_path), "--input", "x.json"]) == 1
    assert "geovla_planner.json" in capsys.readouterr().err
    config = tmp_path / "ft.yaml"
    config.write_text(f"planner:\n  name: {NAME}\n")
    assert main(["finetune", str(config)]) == 1
    assert "data.scenes" in capsys.readouterr().err
    (tmp_path / "in.json").write_text(json.dumps({"image": "nope.png", "history": [], "ego_state": {}, "command": 0}))
    (tmp_path / "geovla_planner.json").write_text(json.dumps({"planner": NAME}))
    save_file({k: v.contiguous() for k, v in build().state_dict().items()}, str(tmp_path / "weights.safetensors"))
    assert main(["plan", "--planner", str(tmp_path), "--input", str(tmp_path / "in.json")]) == 1
    assert "field 'image'" in capsys.readouterr().err
