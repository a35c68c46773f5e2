"""Atomic stage-1 checkpoints, and exact continuation of a run killed with SIGKILL."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))

from _stage1_toy import ToyBackbone, toy_config  # noqa: E402

from geovla_core.recipe.checkpoint import (CheckpointError, list_checkpoints, load_checkpoint,  # noqa: E402
                                           rng_state, save_checkpoint, set_rng_state)
from geovla_core.recipe.optim import build_scheduler  # noqa: E402
from geovla_core.recipe.config import OptimSettings  # noqa: E402

HERE = Path(__file__).parent
CHILD = HERE / "_stage1_child.py"


def _env():
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("WORLD_SIZE", None)
    return env


def test_roundtrip_prunes_and_leaves_no_temporary_files(tmp_path):
    w = torch.nn.Parameter(torch.randn(3, 2))
    opt = torch.optim.AdamW([w], lr=0.1)
    sched = build_scheduler(opt, OptimSettings(warmup_steps=2), 10)
    for step in range(1, 4):
        w.grad = torch.randn(3, 2)
        opt.step(), sched.step()
        save_checkpoint(tmp_path, step, {"w": w}, opt, sched, [rng_state()], {"note": "x"}, keep=2)
    assert [p.name for p in list_checkpoints(tmp_path)] == ["step-00000002.safetensors", "step-00000003.safetensors"]
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    ck = load_checkpoint(list_checkpoints(tmp_path)[-1])
    assert ck.step == 3 and torch.equal(ck.params["w"], w.detach()) and ck.meta == {"note": "x"}
    opt2 = torch.optim.AdamW([torch.nn.Parameter(torch.zeros(3, 2))], lr=0.1)
    opt2.load_state_dict(ck.optimizer)
    assert torch.equal(opt2.state_dict()["state"][0]["exp_avg"], opt.state_dict()["state"][0]["exp_avg"])
    sched2 = build_scheduler(opt2, OptimSettings(warmup_steps=2), 10)
    sched2.load_state_dict(ck.scheduler)
    assert sched2.get_last_lr() == sched.get_last_lr()
    import numpy as np
    import random

    state = rng_state()
    expected = (torch.rand(4), np.random.rand(2), random.random())
    save_checkpoint(tmp_path, 9, {"w": w}, opt, sched, [state], {}, keep=5)
    torch.rand(10), np.random.rand(3), random.random()  # move every generator on
    set_rng_state(load_checkpoint(tmp_path / "step-00000009.safetensors").rng[0])
    again = (torch.rand(4), np.random.rand(2), random.random())
    assert torch.equal(expected[0], again[0]) and (expected[1] == again[1]).all() and expected[2] == again[2]


def test_torn_checkpoint_is_a_clear_error(tmp_path):
    bad = tmp_path / "step-00000001.safetensors"
    bad.write_bytes(b"\x10\x00\x00\x00garbage")
    with pytest.raises(CheckpointError, match="step-00000001"):
        load_checkpoint(bad)


@pytest.mark.slow
def test_sigkill_then_resume_ends_with_the_same_weights(tmp_path):
    from geovla_core.recipe.stage1 import pretrain
    from geovla_core.recipe.synthetic import make_synthetic_geoqa

    run = tmp_path / "killed"
    proc = subprocess.run([sys.executable, str(CHILD), str(run), "--steps", "8", "--every", "2", "--kill-at", "5",
                           "--dropout", "0.1"], env=_env(), capture_output=True, text=True, timeout=240)
    assert proc.returncode == -9, proc.stderr[-2000:]  # it really died by SIGKILL
    assert not (run / "final.safetensors").exists()
    assert [p.name for p in list_checkpoints(run / "checkpoints")][-1] == "step-00000004.safetensors"

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the child runs single-threaded; match it for bitwise-equal float sums
    try:
        data = make_synthetic_geoqa(48, seed=1, height=32, width=32)
        cfg = toy_config(max_steps=8, checkpoint_every=2, **{"lora.dropout": 0.1, "optim.grad_accum": 1})
        resumed = pretrain(ToyBackbone(seed=0), data, cfg, run, resume=True).backbone.state_dict()
        straight = pretrain(ToyBackbone(seed=0), data, cfg, tmp_path / "straight").backbone.state_dict()
    finally:
        torch.set_num_threads(threads)
    assert all(torch.equal(resumed[k], straight[k]) for k in straight), "resumed run diverged"
    steps = [r["step"] for r in map(__import__("json").loads, (run / "metrics.jsonl").read_text().splitlines())
             if "loss" in r]
    assert steps == list(range(1, 9))  # the log has each step once: redone steps after the checkpoint replaced
    # and resuming from a different process count is refused rather than silently diverging
    ck = load_checkpoint(list_checkpoints(run / "checkpoints")[-1])
    assert ck.meta["world_size"] == 1
