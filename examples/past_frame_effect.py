"""DynVLA with and without its earlier input frame (t - 1 s, ``past_frame``), identical stage-2 settings.

The quickstart's data and stage-2 settings (``effect_setup.py``, scaled by the options below), the tiny random
LLaVA-style backbone (no stage 1). DynVLA as the quickstart configures it with DynVLA's dynamics tokens
(``dynamics_transitions=2``, as in ``DynVLAConfig.original()``; ``--no-dynamics`` leaves them off), once reading
the current front image only and once with ``past_frame=true``: the front image 1 s earlier, rendered by the
scene dataset from the scenes' past agents and ego history, encoded by the same backbone, the decoder
cross-attending to both frames' tokens. Stage 2 uses the quickstart's feature cache in both arms (with the
earlier frame it holds both frames' tokens). Prints and writes ``results.json``: PDMS of each on both held-out
sets, the per-scene paired difference (with minus without) and its 95 % bootstrap interval, the stage-2 time and
feature-cache size of each, ``plan()`` latency of each (interleaved calls) and their ratio, and the load average.

    nice -n 10 python examples/past_frame_effect.py --out runs/past_frame_effect [--scenes 500] [--eval 150]
"""

from __future__ import annotations

import argparse
import json
import os
import time

from effect_setup import add_data_args, build_data, run_example

WITH, WITHOUT = "with the t-1 s frame", "without the t-1 s frame"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_data_args(ap, "runs/past_frame_effect")
    ap.add_argument("--no-dynamics", action="store_true", help="both arms without DynVLA's dynamics tokens")
    ap.add_argument("--latency-calls", type=int, default=20)
    args = ap.parse_args()

    from geovla_core.seeding import derive_seed

    t0 = time.perf_counter()
    load = {"start": os.getloadavg()}
    data = build_data(args)
    base = {} if args.no_dynamics else {"dynamics_transitions": 2}
    rows: dict = {}
    planners: dict = {}
    stage2: dict = {}
    seed = derive_seed(args.seed, "stage2", "dynvla")
    for label, extra in ((WITHOUT, {}), (WITH, {"past_frame": True})):
        run = label.replace(" ", "_")
        t = time.perf_counter()
        planner = planners[label] = data.stage2("dynvla", seed, {**base, **extra}, run=run)
        summary = json.loads((data.out / "stage2" / run / "stage2_summary.json").read_text())
        stage2[label] = {"seconds": time.perf_counter() - t,
                         **{k: summary.get(k) for k in ("cache_bytes", "cache_build_s", "final_loss")}}
        rows[label] = data.evaluate(f"DynVLA {label}", planner, seed)
    load["after_training"] = os.getloadavg()
    latency = data.latency(planners, args.latency_calls)
    load["end"] = os.getloadavg()
    results: dict = {"args": vars(args), "train_scenes": len(data.train), "config": base, "stage2": stage2,
                     "latency_s": latency, "latency_ratio_with_over_without": latency[WITH] / latency[WITHOUT],
                     "load_average_1_5_15": load, "sets": data.paired(rows, WITH, WITHOUT)}
    print(f"plan() latency with / without the t-1 s frame: x{results['latency_ratio_with_over_without']:.2f}", flush=True)
    results["seconds"] = time.perf_counter() - t0
    data.write_results(results)


if __name__ == "__main__":
    run_example(main)
