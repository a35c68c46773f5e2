"""Planner inference latency, Geo-VLA vs baseline, and stage-2 throughput with and without the feature cache.

The paper's claim is that Geo-VLA adds no inference cost: Phi* is the baseline backbone with LoRA merged
into its weights and the decoder is the baseline's. For each planner (dynvla, recogdrive) we build the
baseline on a tiny LLaVA-style backbone and the Geo-VLA version on the same backbone after stage 1
(a few steps on synthetic Geo-QA), with the same decoder sizes and weights, and time ``plan()`` on the
same inputs in one process, interleaving the two so that machine load affects both alike.

Stage 2: samples/s of ``finetune`` recomputing the frozen backbone every step versus reading the
memory-mapped cache (its default storage; every storage side by side: bench_feature_cache.py), and the
cache's size and build time.

    python benchmarks/bench_planners.py [--calls 40] [--samples 64] [--epochs 3] [--threads 1]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from plan_timing import geo_vla_backbone, mean_tokens, time_plans


def planning_samples(n: int, seed: int = 0, shape=(64, 128)):
    from geovla_core import Command, EgoState, PlanningInput, Trajectory

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        cmd = Command(int(rng.integers(0, 3)))
        v = float(rng.uniform(2, 12))
        t = np.arange(1, 9) * 0.5
        yaw = (1 - int(cmd)) * 0.2 * t
        poses = np.stack([v * t, v * t * np.sin(yaw) * 0.5, yaw], 1)
        hist = np.stack([v * np.arange(-3, 1) * 0.5, np.zeros(4), np.zeros(4)], 1)
        img = rng.integers(0, 255, (*shape, 3)).astype(np.uint8)
        out.append((PlanningInput(img, hist, EgoState((v, 0.0)), cmd), Trajectory(poses)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=40)
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from geovla_core import get_registry
    from geovla_core.recipe.stage2 import finetune

    work = Path(tempfile.mkdtemp(prefix="bench_planners_"))
    base = get_registry("backbone").get("llava")({"tiny": {"seed": 0}})
    print(f"backbone: tiny llava, hidden {base.hidden_size}, "
          f"{sum(p.numel() for p in base.parameters()) / 1e6:.2f} M parameters, {args.threads} thread(s)")
    t0 = time.perf_counter()
    phi_star = geo_vla_backbone(base, 5, work / "stage1")
    print(f"stage 1 (5 steps, LoRA merged): {time.perf_counter() - t0:.1f} s")

    data = planning_samples(args.samples)
    inputs = [s[0] for s in data]
    sizes = {"dynvla": dict(d_model=128, num_layers=2, num_heads=4, ffn_dim=512),
             "recogdrive": dict(d_model=128, num_layers=4, num_heads=4)}
    print("\ninference latency of plan() (one input), median over calls")
    print(f"{'planner':<12}{'baseline ms':>13}{'geo-vla ms':>12}{'ratio':>8}   notes")
    for name, size in sizes.items():
        factory = get_registry("planner").get(name)
        torch.manual_seed(0)
        baseline = factory({"backbone": base, **size})
        geo = factory({"backbone": phi_star, **size})
        geo.decoder.load_state_dict(baseline.decoder.state_dict())  # same decoder weights and sizes
        times, _ = time_plans({"baseline": baseline, "geo": geo}, inputs, args.calls)
        b, g = statistics.median(times["baseline"]) * 1e3, statistics.median(times["geo"]) * 1e3
        note = ""
        if name == "dynvla":  # autoregressive: cost follows the number of tokens each one decodes
            tb, tg = (mean_tokens(p, inputs[: args.calls]) for p in (baseline, geo))
            note = f"   tokens/plan {tb:.2f} vs {tg:.2f}; per token {b / tb:.2f} vs {g / tg:.2f} ms"
        print(f"{name:<12}{b:>13.2f}{g:>12.2f}{g / b:>8.3f}{note}")

    print(f"\nstage 2 throughput ({args.samples} samples, {args.epochs} epochs, batch 16, recogdrive decoder)")
    print(f"{'mode':<14}{'train samples/s':>16}{'cache build s':>15}{'cache MB':>10}{'end-to-end s':>14}")
    for cached in (False, True):
        torch.manual_seed(0)
        planner = get_registry("planner").get("recogdrive")({"backbone": phi_star, **sizes["recogdrive"]})
        t0 = time.perf_counter()
        res = finetune(planner, data, {"epochs": args.epochs, "batch_size": 16, "progress": False, "device": "cpu",
                                       "save_planner": False, "cache": {"enabled": cached, "reuse": False}},
                       work / f"stage2_{cached}")
        wall = time.perf_counter() - t0
        build = f"{res.cache_build_s:.2f}" if res.cache_build_s is not None else "-"
        size = f"{res.cache_bytes / 1e6:.2f}" if res.cache_bytes else "-"
        print(f"{'feature cache' if cached else 'recompute':<14}{res.samples_per_s:>16.1f}{build:>15}{size:>10}{wall:>14.1f}")
        if cached:
            cache_size_ratio(work / f"stage2_{cached}" / "feature_cache")


def cache_size_ratio(directory) -> None:
    """The cache against a float32 cache of every sample's full sequence padded to the longest one (what a
    padded full-precision cache, as ReCogDrive's, holds)."""
    from geovla_core.recipe.feature_cache import FeatureCache

    cache = FeatureCache(directory)
    n, d = int(cache.meta["num_samples"]), int(cache.meta["hidden_size"])
    longest = int(np.diff(cache.offsets).max())
    full = n * longest * d * 4
    storage = "/".join(x for x in cache.storage if x)
    print(f"feature cache ({storage}) {cache.nbytes / 1e6:.2f} MB vs float32 full-sequence cache {full / 1e6:.2f} MB "
          f"({n} samples x {longest} tokens x {d}): ratio {cache.nbytes / full:.3f} (goal <= 0.25)")


if __name__ == "__main__":
    main()
