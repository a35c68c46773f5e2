"""PDM-Closed (the cold path's reference planner) stage by stage: ``python benchmarks/bench_reference_planner.py``.

Scenes: the NAVSIM fixtures and their distinct shifted repeats (as in bench_pdms.py), references dropped.
For each batch size (1 = one scene at a time, the baseline; then the scorer's chunk size) it prints the CPU
milliseconds per scene of every stage of :func:`geovla_core.scoring.reference_planner.plan_references`
(forecast, proposals, simulation of the 15 proposals, their metrics, choice and extension), measured in
this process with ``time.process_time`` (CPU time moves less with the machine's load than wall time), and
the ratio of each stage to the baseline.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def stages(prepared, config) -> dict[str, float]:
    """CPU seconds of each stage of plan_references on ``prepared`` (the same calls, timed one by one)."""
    from geovla_core.scoring.engine import aggregate, metrics_of_scenes
    from geovla_core.scoring.reference_planner import ProposalGenerator, planning_inputs_many, planning_scene
    from geovla_core.scoring.simulation import simulate

    out = {}
    t = time.process_time()
    inputs = planning_inputs_many(prepared, config)
    out["forecast (planning_inputs_many)"], t = time.process_time() - t, time.process_time()
    gen = ProposalGenerator(inputs, config)
    props = gen.proposals
    out["proposals (ProposalGenerator)"], t = time.process_time() - t, time.process_time()
    with np.errstate(all="ignore"):
        states = simulate(props.reshape(-1, *props.shape[2:]),
                          np.repeat(np.array([i.initial_state for i in inputs]), props.shape[1], axis=0))
    states = states.reshape(props.shape[0], props.shape[1], *states.shape[1:])
    out["simulation of the proposals"], t = time.process_time() - t, time.process_time()
    scored = metrics_of_scenes([planning_scene(p, i) for p, i in zip(prepared, inputs)], list(states))
    out["metrics of the proposals"], t = time.process_time() - t, time.process_time()
    gen.extend(np.array([int(np.argmax(aggregate(m).score)) for m in scored]))
    out["choice and extension to 5 s"] = time.process_time() - t
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=256)
    ap.add_argument("--chunk", type=int, default=64, help="batch size of the batched run (the scorer's chunk)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per batch size; the fastest is printed")
    args = ap.parse_args()
    import dataclasses

    from bench_pdms import load
    from geovla_core.scoring.constants import ReferencePlannerConfig
    from geovla_core.scoring.engine import PreparedScene

    config = ReferencePlannerConfig()
    scenes, _ = load(args.scenes, cold=True)
    prepared = [PreparedScene.build(dataclasses.replace(s, reference_trajectory=None)) for s in scenes]
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())} ({os.cpu_count()} CPUs); "
          f"{len(prepared)} scenes")
    table = {}
    for batch in (1, args.chunk):
        best = None
        for _ in range(args.repeat):
            total: dict[str, float] = {}
            for i in range(0, len(prepared), batch):
                for k, v in stages(prepared[i:i + batch], config).items():
                    total[k] = total.get(k, 0.0) + v
            if best is None or sum(total.values()) < sum(best.values()):
                best = total
        table[batch] = {k: v / len(prepared) * 1e3 for k, v in best.items()}
    base, batched = table[1], table[args.chunk]
    print(f"\n{'stage (CPU ms per scene)':<36}{'1 at a time':>12}{f'batch {args.chunk}':>12}{'x faster':>10}")
    for k in base:
        print(f"{k:<36}{base[k]:12.2f}{batched[k]:12.2f}{base[k] / batched[k]:10.1f}")
    tb, tc = sum(base.values()), sum(batched.values())
    print(f"{'PDM-Closed total':<36}{tb:12.2f}{tc:12.2f}{tb / tc:10.1f}")
    print(f"PDM-Closed alone: {1e3 / tc:.0f} scenes per CPU-second batched, {1e3 / tb:.0f} one at a time")
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
