"""The same stage-1 run under torchrun with 2 gloo processes matches one process with the same global batch."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))

from _stage1_toy import ToyBackbone, toy_config  # noqa: E402


@pytest.mark.slow
def test_two_process_gloo_ddp_matches_one_process(tmp_path):
    from geovla_core.recipe.stage1 import pretrain
    from geovla_core.recipe.synthetic import make_synthetic_geoqa

    env = dict(os.environ, OMP_NUM_THREADS="1")
    for key in ("WORLD_SIZE", "RANK", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        env.pop(key, None)
    proc = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
         str(HERE / "_stage1_child.py"), str(tmp_path / "ddp"), "--steps", "6", "--every", "3"],
        env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ddp = load_file(str(tmp_path / "ddp" / "final.safetensors"))

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        data = make_synthetic_geoqa(48, seed=1, height=32, width=32)
        single = pretrain(ToyBackbone(seed=0), data, toy_config(max_steps=6, checkpoint_every=3), tmp_path / "one")
    finally:
        torch.set_num_threads(threads)
    ref = single.backbone.state_dict()
    start = ToyBackbone(seed=0).state_dict()
    moved = max((ref[k] - start[k]).abs().max().item() for k in ref)
    diff = max((ref[k] - ddp[k]).abs().max().item() for k in ref)
    assert moved > 1e-3  # training changed the weights ...
    assert diff < 1e-5, f"DDP differs from one process by {diff}"  # ... identically in both runs
    # only rank 0 wrote: one log, one set of checkpoints
    assert (tmp_path / "ddp" / "metrics.jsonl").read_text().count('"step": 6') >= 1
    assert [p.name for p in (tmp_path / "ddp" / "checkpoints").iterdir()] == ["step-00000003.safetensors"]
