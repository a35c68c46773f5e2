"""What the planner-latency benchmarks share: the Geo-VLA backbone Phi* after a few stage-1 steps, ``plan()``
timed with the planners' calls interleaved, and the tokens a DynVLA decoder emits per plan.

Imported by ``bench_planners.py`` and ``bench_table2_overhead.py`` (run as scripts, so this folder is on
``sys.path``)."""

from __future__ import annotations

import copy
import dataclasses
import time
from pathlib import Path

import torch


def geo_vla_backbone(base, steps: int, work: Path):
    """Phi*: a copy of ``base`` after ``steps`` stage-1 steps on synthetic Geo-QA, LoRA merged (the baseline's
    architecture). Weights need no real training for a latency measurement."""
    from geovla_core.recipe.stage1 import pretrain
    from geovla_core.recipe.synthetic import make_synthetic_geoqa

    return pretrain(copy.deepcopy(base), make_synthetic_geoqa(32, 0), {
        "max_steps": steps, "device": "cpu", "progress": False, "tensorboard": False, "checkpoint_every": 0,
        "save_adapter": False, "save_merged": False, "data": {"batch_size": 8, "eval_size": 8}}, work).backbone


def time_plans(planners: dict, inputs, calls: int) -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    """Wall and CPU seconds of each planner's ``plan()`` over ``calls`` inputs, after one warm-up call each.

    The planners take turns on every input, in an order rotated each call so that load drifts hit all alike;
    the CPU time is this thread's, far less sensitive to other load than the wall time."""
    wall = {name: [] for name in planners}
    cpu = {name: [] for name in planners}
    for p in planners.values():
        p.plan(inputs[0])
    for i in range(calls):
        x = inputs[i % len(inputs)]
        order = list(planners.items())
        order = order[i % len(order):] + order[:i % len(order)]
        for name, p in order:
            t0, c0 = time.perf_counter(), time.thread_time()
            p.plan(x)
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.thread_time() - c0)
    return wall, cpu


@torch.no_grad()
def mean_tokens(planner, inputs) -> float:
    """Mean number of action tokens a DynVLA decoder emits per input (+1 for the decoding step of <EOA>; a
    variant's extra tokens appended as at inference)."""
    from geovla_core import images_to_tensor, stack_inputs

    counts = []
    for x in inputs:
        b = stack_inputs([x])
        feats = planner.backbone.encode(images_to_tensor(b["images"]), planner.prompts([x]))
        decoder = planner.decoder
        if hasattr(decoder, "inference_inputs"):  # a variant
            feats = decoder.augment(dataclasses.replace(feats, side=decoder.inference_inputs([x])))[0]
            decoder = decoder.inner
        ids = decoder.generate(feats, torch.from_numpy(b["history"]), torch.from_numpy(b["ego_state"]),
                               torch.from_numpy(b["command"]))
        counts.append(len(ids[0]))
    return float(sum(counts) / len(counts))
