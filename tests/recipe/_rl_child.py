"""Child process of the RL tests: RL on the toy Gaussian policy; every rank saves its final weights.

    python _rl_child.py OUT_DIR                        # under torchrun (test_rl_ddp.py): 4 steps, checkpoints every 2
    python _rl_child.py OUT_DIR --steps 6 --every 3 --kill-at 4   # SIGKILLs itself after step 4 (test_rl.py)
"""

from __future__ import annotations

import argparse
import os
import signal
from importlib import util as _u
from pathlib import Path

import torch
from safetensors.torch import save_file

_spec = _u.spec_from_file_location("_rl_parts", Path(__file__).with_name("test_rl.py"))
_parts = _u.module_from_spec(_spec)
_spec.loader.exec_module(_parts)

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("out", type=Path)
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--every", type=int, default=2)
    ap.add_argument("--kill-at", type=int, default=0)
    args = ap.parse_args()
    out = args.out
    torch.set_num_threads(1)

    def killer(step, record):
        if step == args.kill_at:
            os.kill(os.getpid(), signal.SIGKILL)  # a hard kill, mid-run, after a step and before the next checkpoint

    res = _parts.reinforce(_parts._planner(), _parts.DATA, _parts.reward,
                           _parts._cfg(steps=args.steps, checkpoint_every=args.every), out, callbacks=[killer])
    rank = int(os.environ.get("RANK", "0"))
    save_file({k: v.contiguous() for k, v in res.planner.decoder.state_dict().items()},
              str(out / f"rank{rank}.safetensors"))
