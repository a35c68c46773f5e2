"""``geovla rl`` on a few generated scenes: PDMS rewards from geovla's scorer, a saved planner, resume."""

from __future__ import annotations

import json
import types
from importlib import util as _u
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file, save_file

from geovla_core import ConfigError, VLAPlanner, hookimpl, register_plugin, unregister_plugin
from geovla_core.cli.main import main
from geovla_core.testing import TinyBackbone

_spec = _u.spec_from_file_location("_rl_parts", Path(__file__).with_name("test_rl.py"))
_parts = _u.module_from_spec(_spec)
_spec.loader.exec_module(_parts)
NAME = "rl-cli-test"


class SavablePlanner(VLAPlanner):
    def save_pretrained(self, directory):
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        save_file({k: v.contiguous() for k, v in self.decoder.state_dict().items()}, str(d / "weights.safetensors"))
        (d / "geovla_planner.json").write_text(json.dumps({"planner": NAME}))


def build(config=None):
    config = dict(config or {})
    torch.manual_seed(0)
    planner = SavablePlanner(TinyBackbone(16), _parts.GaussianPolicy())
    if config.get("pretrained"):
        planner.decoder.load_state_dict(load_file(str(Path(config["pretrained"]) / "weights.safetensors")))
    return planner


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    from geovla_core.scenes.build import BuildConfig, build_dataset, bundled_map_files
    from geovla_core.scenes.camera import CameraConfig

    out = tmp_path_factory.mktemp("scenes")
    maps = [p for p in bundled_map_files() if "simple_4way" in p.name]
    build_dataset(BuildConfig(maps=maps, n=4, seed=0, include_logged=False, camera=CameraConfig(height=32, width=64)),
                  out, overwrite=True)
    return out


@pytest.fixture
def registered():
    mod = types.ModuleType("rl_cli_test_plugin")
    mod.geovla_register_planners = hookimpl(lambda register: register(NAME, build))
    name = register_plugin(mod, "rl_cli_test_plugin")
    yield
    unregister_plugin(name)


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
