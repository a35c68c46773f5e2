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
from ..types import CURRENT_FRAME, PlanningInput, Trajectory

__all__ = ["as_plan_sample", "encode_samples", "PlanContext", "planner_dataset"]


def planner_dataset(dataset: Any, planner: Any) -> Any:
    """``dataset`` as ``planner`` reads it: for a planner declaring earlier front frames (``input_frames``) a
    dataset that can supply them (``with_input_frames``, e.g. a :class:`~geovla_core.scenes.SceneDataset`,
    which renders them from the scenes' past agents) is asked to; any other dataset is returned as it is, its
    inputs must carry them (``PlanningInput.past_images``; a missing one is a one-line error when encoding).
    A planner reading the current image only gets ``dataset`` untouched (nothing is rendered)."""
    from ..planner import input_frames

    frames = input_frames(planner)
    if frames == CURRENT_FRAME:
        return dataset
    view = getattr(dataset, "with_input_frames", None)
    who = f"planner '{getattr(planner, 'name', type(planner).__name__)}'"
    return view(frames, who) if callable(view) else dataset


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


def encode_samples(planner: Any, dataset: Sequence[Any], ctx: "PlanContext", indices: Sequence[int],
                   device: torch.device):
    """F of samples ``indices`` (no gradients): the current images, and the earlier frames of a planner reading
    them; what stage 2 and RL feed the decoder."""
    from ..planner import encode_inputs, input_frames

    inputs = [as_plan_sample(dataset[i], i)[0] for i in indices]
    with torch.no_grad():
        return encode_inputs(planner.backbone, inputs, [ctx.prompts[i] for i in indices], input_frames(planner),
                             device)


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
            for t, past in zip(inp.past_times_s, inp.past_images):  # only inputs of a planner reading them
                digest.update(f"{t:+.6f}".encode())
                digest.update(hashlib.blake2b(past.tobytes(), digest_size=16).digest())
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
