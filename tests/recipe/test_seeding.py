"""Seeding isolation (issue 18 item 7): every stage draws from its own seeded generator, independent of
what ran before it in the process; the same config gives the same weights."""

from __future__ import annotations

import random
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from geovla_core import VLAPlanner
from geovla_core.cli.main import main
from geovla_core.recipe.stage2 import finetune
from geovla_core.seeding import derive_seed, isolated_rng
from geovla_core.testing import TinyBackbone, planning_dataset, torch_threads

sys.path.insert(0, str(Path(__file__).parent))
from _cli_planner import planner_factory, registered_planner, sibling, simple_scenes  # noqa: E402

_parts = sibling("test_stage2.py", "_stage2_parts_seeding")
NAME = "seeding-test-planner"
# like a real plugin factory: the decoder is initialised from the global generator, unseeded here
build = planner_factory(NAME, _parts.Decoder, seed=None)


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


@pytest.fixture
def registered():
    with registered_planner(NAME, build):
        yield


def test_derive_seed_is_stable_and_separates_streams():
    assert derive_seed(0, "stage2", "dynvla") == derive_seed(0, "stage2", "dynvla")
    seeds = {derive_seed(s, name) for s in range(3) for name in ("a", "b", "c")}
    assert len(seeds) == 9 and all(0 <= s < 2**63 for s in seeds)


def test_isolated_rng_seeds_the_block_and_restores_the_outside():
    torch.manual_seed(123)
    np.random.seed(123)
    random.seed(123)
    expected = (torch.rand(3), np.random.rand(3), random.random())
    torch.manual_seed(123)
    np.random.seed(123)
    random.seed(123)
    with isolated_rng(7):
        inside = torch.rand(2), np.random.rand(2)
    with isolated_rng(7):
        again = torch.rand(2), np.random.rand(2)
    assert torch.equal(inside[0], again[0]) and np.array_equal(inside[1], again[1])
    after = (torch.rand(3), np.random.rand(3), random.random())
    assert torch.equal(after[0], expected[0]) and np.array_equal(after[1], expected[1]) and after[2] == expected[2]


def test_stage2_does_not_depend_on_or_change_the_process_random_state(tmp_path):
    data = planning_dataset(16, seed=0)
    cfg = {"epochs": 2, "batch_size": 8, "progress": False, "save_planner": False}
    weights = []
    for i, junk in enumerate((0, 5)):
        torch.manual_seed(0)
        planner = VLAPlanner(TinyBackbone(16), _parts.Decoder())
        torch.rand(junk)  # what ran before the stage differs
        state = torch.random.get_rng_state()
        finetune(planner, data, cfg, tmp_path / f"run{i}")
        assert torch.equal(torch.random.get_rng_state(), state), "stage 2 leaked into the global generator"
        weights.append({k: v.clone() for k, v in planner.decoder.state_dict().items()})
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])


def _finetune_cli(config: Path, scenes: Path, out: Path) -> dict[str, torch.Tensor]:
    assert main(["finetune", str(config), f"data.scenes={scenes}", f"output_dir={out}"]) == 0
    return load_file(str(out / "planner" / "weights.safetensors"))


def test_finetune_twice_with_the_same_config_gives_the_same_weights(registered, tmp_path, capsys):
    scenes = simple_scenes(tmp_path / "scenes", n=6)
    config = tmp_path / "ft.yaml"
    config.write_text(f"planner:\n  name: {NAME}\n  config: {{}}\ndata:\n  scenes: null\n  split: train\n"
                      "finetune:\n  seed: 3\n  epochs: 2\n  batch_size: 4\n  progress: false\n")
    torch.manual_seed(0)
    first = _finetune_cli(config, scenes, tmp_path / "a")
    torch.rand(17)  # another command ran in between in the same process
    second = _finetune_cli(config, scenes, tmp_path / "b")
    capsys.readouterr()
    assert first.keys() == second.keys()
    assert all(torch.equal(first[k], second[k]) for k in first), "same config, different weights"
