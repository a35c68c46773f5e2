"""RL under torchrun with 2 gloo processes: each rank samples its share, gradients are averaged, so both
ranks end with the same weights; rank 0 alone writes the log and the checkpoints."""

from __future__ import annotations

import os
import subprocess
import sys
from importlib import util as _u
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

HERE = Path(__file__).parent
_spec = _u.spec_from_file_location("_rl_parts", HERE / "test_rl.py")
_parts = _u.module_from_spec(_spec)
_spec.loader.exec_module(_parts)


@pytest.mark.slow
def test_rl_under_torchrun_keeps_the_ranks_in_step(tmp_path):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    for key in ("WORLD_SIZE", "RANK", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        env.pop(key, None)
    proc = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
         str(HERE / "_rl_child.py"), str(tmp_path)], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    a, b = load_file(str(tmp_path / "rank0.safetensors")), load_file(str(tmp_path / "rank1.safetensors"))
    start = _parts._planner().decoder.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert max((a[k] - v).abs().max().item() for k, v in start.items()) > 1e-3
    assert (tmp_path / "metrics.jsonl").read_text().count('"step": 4') == 1
    assert [p.name for p in (tmp_path / "checkpoints").iterdir()] == ["step-00000002.safetensors"]
