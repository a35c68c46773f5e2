"""``geovla rl`` on a few generated scenes: PDMS rewards from geovla's scorer, a saved planner, resume."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from geovla_core import ConfigError
from geovla_core.cli.main import main

sys.path.insert(0, str(Path(__file__).parent))
from _cli_planner import planner_factory, registered_planner, sibling, simple_scenes  # noqa: E402

NAME = "rl-cli-test"
build = planner_factory(NAME, sibling("test_rl.py", "_rl_parts").GaussianPolicy, decoder_only=True)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    return simple_scenes(tmp_path_factory.mktemp("scenes"), n=4)


@pytest.fixture
def registered():
    with registered_planner(NAME, build):
        yield


def test_rl_from_the_command_line(scenes, registered, tmp_path, capsys):
    config = tmp_path / "rl.yaml"
    config.write_text(f"planner:\n  name: {NAME}\ndata:\n  scenes: null\n  split: null\n"
                      "rl:\n  preset: grpo\n  steps: 4\n  scenes_per_step: 2\n  group: 4\n  progress: false\n"
                      "  checkpoint_every: 2\n  device: cpu\n")
    args = ["rl", str(config), f"data.scenes={scenes}", f"output_dir={tmp_path / 'run'}"]
    assert main(args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"] == 4 and summary["reward_samples_per_s"] > 0 and 0 <= summary["reward_last"] <= 1
    assert Path(summary["planner_dir"], "weights.safetensors").is_file()
    assert (tmp_path / "run" / "checkpoints").is_dir() and (tmp_path / "run" / "metrics.jsonl").is_file()
    again = ["rl", str(config), f"data.scenes={scenes}", f"output_dir={tmp_path / 'run2'}",
             f"planner.pretrained={summary['planner_dir']}", "rl.steps=2"]
    assert main(again) == 0  # RL continues from a saved planner
    capsys.readouterr()
    with pytest.raises(ConfigError, match="group"):
        from geovla_core.cli.rl import run
        import argparse
        run(argparse.Namespace(config=str(config), overrides=[f"data.scenes={scenes}", "rl.group=1",
                                                             f"output_dir={tmp_path / 'bad'}"], resume=False))
