"""Stage-2 feature cache: size of each storage against a float32 full-sequence cache, its error, and stage 2's memory.

One process encodes the planning samples once with a tiny LLaVA-style backbone (the baseline: a float32 cache
of every sample's full sequence padded to the longest, as ReCogDrive's padded full-precision cache holds) and
writes the cache in each storage (float16; int8 with per-token scales; int8 with per-channel scales over each
encode batch). For each it prints the bytes on disk and their ratio to the baseline (goal <= 0.25), the build
time, and the reconstruction error against the live features. Then stage 2 (recogdrive decoder, one epoch)
runs in a fresh child process per mode (no cache, each storage) and its peak RSS and training samples/s are
printed beside each other.

    python benchmarks/bench_feature_cache.py [--samples 64] [--threads 1] [--no-rss]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_planners import planning_samples  # noqa: E402 (the same synthetic planning samples)

STORAGES = [("float16", "token"), ("int8", "token"), ("int8", "channel")]
DECODER = dict(d_model=128, num_layers=4, num_heads=4)
ENCODE_BATCH = 32  # Stage2Config.encode_batch_size's default: one channel-scale block per encode batch


def label(dtype: str, scales: str) -> str:
    return dtype if dtype == "float16" else f"{dtype}/{scales}"


def backbone_and_planner():
    from geovla_core import get_registry

    torch.manual_seed(0)
    backbone = get_registry("backbone").get("llava")({"tiny": {"seed": 0}})
    return backbone, get_registry("planner").get("recogdrive")({"backbone": backbone, **DECODER})


def child(mode: str, samples: int, threads: int, work: Path) -> None:
    """One stage-2 run in this (fresh) process; prints its peak RSS as JSON."""
    from geovla_core.recipe.stage2 import finetune

    torch.set_num_threads(threads)
    data = planning_samples(samples)
    _, planner = backbone_and_planner()
    cache = {"enabled": False} if mode == "none" else \
        {"enabled": True, "reuse": False, "dtype": mode.split("/")[0], "int8_scales": (mode.split("/") + ["token"])[1]}
    before = _status_kib("VmRSS")
    reset = _reset_peak_rss()  # so that VmHWM is the peak of stage 2 itself, not of importing torch
    res = finetune(planner, data, {"epochs": 1, "batch_size": 16, "progress": False, "device": "cpu",
                                   "save_planner": False, "cache": cache}, work)
    print(json.dumps({"maxrss_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, "rss_before_kib": before,
                      "stage2_peak_kib": _status_kib("VmHWM") if reset else None,
                      "samples_per_s": res.samples_per_s, "final_loss": res.history[-1]["loss"]}))


def _status_kib(field: str) -> int | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1])
    except OSError:
        pass
    return None


def _reset_peak_rss() -> bool:
    """Linux: writing 5 to /proc/self/clear_refs resets the peak RSS (VmHWM) to the current RSS."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--no-rss", action="store_true", help="skip the stage-2 peak-RSS children")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--work", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child(args.child, args.samples, args.threads, Path(args.work))
    torch.set_num_threads(args.threads)

    from geovla_core import images_to_tensor, stack_inputs
    from geovla_core.planner import BackboneOutput
    from geovla_core.recipe.feature_cache import build_feature_cache

    work = Path(tempfile.mkdtemp(prefix="bench_feature_cache_"))
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())} ({os.cpu_count()} CPUs)")
    data = planning_samples(args.samples)
    backbone, planner = backbone_and_planner()
    inputs = [s[0] for s in data]
    live = []
    t0 = time.perf_counter()
    with torch.no_grad():
        for start in range(0, len(inputs), ENCODE_BATCH):
            chunk = inputs[start:start + ENCODE_BATCH]
            live.append((list(range(start, start + len(chunk))),
                         backbone.encode(images_to_tensor(stack_inputs(chunk)["images"]), planner.prompts(chunk))))
    encode_s = time.perf_counter() - t0
    d = int(backbone.hidden_size)
    lengths = [int(m.sum()) for _, f in live for m in f.attention_mask]
    valid = torch.cat([f.hidden_states[f.attention_mask.bool()] for _, f in live])
    full = len(lengths) * max(lengths) * d * 4
    print(f"backbone: tiny llava, hidden {d}; {len(lengths)} samples, {min(lengths)}-{max(lengths)} valid tokens "
          f"(mean {np.mean(lengths):.1f}); encoding them: {encode_s:.1f} s")
    print(f"baseline: float32 full-sequence cache {len(lengths)} x {max(lengths)} x {d} x 4 B = {full / 1e6:.2f} MB\n")
    print(f"{'storage':<15}{'MB':>8}{'ratio':>8}{'goal':>6}{'build s':>9}{'rel RMS err':>13}{'max err / max|x|':>18}")
    rms = float(valid.pow(2).mean().sqrt())
    for dtype, scales in STORAGES:
        root = work / f"cache_{dtype}_{scales}"
        batches = ((i, BackboneOutput(f.hidden_states, f.attention_mask)) for i, f in live)
        t0 = time.perf_counter()
        cache = build_feature_cache(root, batches, len(lengths), d, "bench", dtype=dtype, int8_scales=scales)
        build_s = time.perf_counter() - t0
        back = torch.from_numpy(np.concatenate([cache.rows(i) for i in range(len(cache))]))
        err = back - valid
        ratio = cache.nbytes / full
        print(f"{label(dtype, scales):<15}{cache.nbytes / 1e6:>8.3f}{ratio:>8.4f}{'met' if ratio <= 0.25 else 'no':>6}"
              f"{build_s:>9.2f}{float(err.pow(2).mean().sqrt()) / rms:>13.2e}"
              f"{float(err.abs().max() / valid.abs().max()):>18.2e}")
    print("(rel RMS err: RMS of (cached - live) over RMS of the live features, valid tokens only)")

    if args.no_rss:
        return
    print(f"\nstage 2, one epoch of {args.samples} samples (recogdrive decoder, batch 16), a fresh process per mode")
    print(f"{'mode':<15}{'process peak MiB':>17}{'stage-2 peak MiB':>17}{'+ over start':>13}{'x no cache':>11}"
          f"{'train samples/s':>16}{'x no cache':>11}{'final loss':>12}")
    base = None
    for mode in ["none", *(label(*s) for s in STORAGES)]:
        out = subprocess.run([sys.executable, __file__, "--child", mode, "--samples", str(args.samples),
                              "--threads", str(args.threads), "--work", str(work / f"stage2_{mode.replace('/', '_')}")],
                             capture_output=True, text=True, check=True)
        row = json.loads(out.stdout.strip().splitlines()[-1])
        base = base or row
        peak, start = row["stage2_peak_kib"], row["rss_before_kib"]
        grow = (peak - start) if peak and start else None
        base_grow = (base["stage2_peak_kib"] - base["rss_before_kib"]) if base["stage2_peak_kib"] else None
        print(f"{'no cache' if mode == 'none' else mode:<15}{row['maxrss_kib'] / 1024:>17.0f}"
              f"{peak / 1024 if peak else float('nan'):>17.0f}{grow / 1024 if grow else float('nan'):>13.1f}"
              f"{grow / base_grow if grow and base_grow else float('nan'):>11.2f}{row['samples_per_s']:>16.1f}"
              f"{row['samples_per_s'] / base['samples_per_s']:>11.2f}{row['final_loss']:>12.6f}")
    print("(stage-2 peak: the process's peak RSS from just before finetune() to its end; + over start: that peak "
          "minus the RSS before it)")
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
