"""Planning samples as the decoder-training recipes (stage 2, RL) read them.

:func:`as_plan_sample` accepts every container a plan dataset may hold; :class:`PlanContext` reads the
small per-sample arrays and the prompts of a whole dataset once.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch

from ..errors import DatasetError
from ..types import PlanningInput, Trajectory

__all__ = ["as_plan_sample", "PlanContext"]


def as_plan_sample(item: Any, index: int) -> tuple[PlanningInput, Trajectory]:
    """One planning sample as ``(PlanningInput, expert Trajectory)``, whatever its container."""
    if isinstance(item, (tuple, list)) and len(item) == 2:
        inp, expert = item
    elif isinstance(item, dict):
        inp, expert = item.get("input"), item.get("expert", item.get("target"))
    else:
        inp, expert = getattr(item, "input", None), getattr(item, "expert", None)
    if not isinstance(inp, PlanningInput) or not isinstance(expert, Trajectory):
        raise DatasetError(f"planning sample {index}: expected (PlanningInput, Trajectory) or an item with "
                           f".input and .expert, got {type(item).__name__}")
    return inp, expert


class PlanContext:
    """The small per-sample arrays (history, ego, command, expert) and the prompts, read once."""

    def __init__(self, dataset: Sequence[Any], prompt: Callable[[PlanningInput], str], num_poses: int) -> None:
        if len(dataset) == 0:
            raise DatasetError("stage 2 got an empty planning dataset")
        hist, ego, cmd, target, self.prompts = [], [], [], [], []
        digest = hashlib.sha256()
        for i in range(len(dataset)):
            inp, expert = as_plan_sample(dataset[i], i)
            if expert.num_poses != num_poses:
                raise DatasetError(f"planning sample {i}: expert has {expert.num_poses} poses, "
                                   f"the decoder predicts {num_poses}")
            p = prompt(inp)
            digest.update(p.encode())
            digest.update(hashlib.blake2b(inp.image.tobytes(), digest_size=16).digest())
            hist.append(inp.history)
            ego.append(inp.ego_state.as_array())
            cmd.append(int(inp.command))
            target.append(expert.poses)
            self.prompts.append(p)
        shapes = {h.shape for h in hist}
        if len(shapes) > 1:
            raise DatasetError(f"planning samples have different history lengths: {sorted(shapes)}")
        self.history = torch.from_numpy(np.stack(hist).astype(np.float32))
        self.ego = torch.from_numpy(np.stack(ego))
        self.command = torch.tensor(cmd, dtype=torch.long)
        self.target = torch.from_numpy(np.stack(target).astype(np.float32))
        self.data_key = digest.hexdigest()

    def __len__(self) -> int:
        return len(self.prompts)
