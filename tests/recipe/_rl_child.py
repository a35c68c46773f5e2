"""torchrun child of test_rl_ddp.py: RL on the toy Gaussian policy; every rank saves its final weights."""

from __future__ import annotations

import os
import sys
from importlib import util as _u
from pathlib import Path

import torch
from safetensors.torch import save_file

_spec = _u.spec_from_file_location("_rl_parts", Path(__file__).with_name("test_rl.py"))
_parts = _u.module_from_spec(_spec)
_spec.loader.exec_module(_parts)

if __name__ == "__main__":
    out = Path(sys.argv[1])
    torch.set_num_threads(1)
    res = _parts.reinforce(_parts._planner(), _parts.DATA, _parts.reward,
                           _parts._cfg(steps=4, checkpoint_every=2), out)
    rank = int(os.environ.get("RANK", "0"))
    save_file({k: v.contiguous() for k, v in res.planner.decoder.state_dict().items()},
              str(out / f"rank{rank}.safetensors"))
