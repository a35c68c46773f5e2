"""Scenes scored per second by the PDM scorer on this machine (run: ``python benchmarks/bench_pdms.py``).

Scenes: the 60 NAVSIM v1.1 reference scenes, repeated under new tokens to ``--scenes`` scenes. Prints
throughput for the naive baseline (one scene at a time, nothing batched or cached, in one process), the
batched scorer (agent proposals of 32 scenes simulated together), the same with a process pool, and with
the on-disk reference cache warm; plus the same-process ratio against the baseline. For scale: NAVSIM's
own ``pdm_score()`` takes ~0.05 s per scene here (~20 scenes/s) and its end-to-end pipeline ~2 scenes/s.
``--planner`` drops the scenes' reference trajectories so the PDM-Closed-like planner runs (cold runs).
"""

from __future__ import annotations

import argparse
import dataclasses
import gzip
import json
import tempfile
import time
from pathlib import Path

from geovla_core.scoring import PDMScorer, scene_from_dict

FIXTURES = Path(__file__).resolve().parent.parent / "tests" / "data" / "navsim-fixtures" / "scenes.jsonl.gz"


def load(n: int, planner: bool):
    with gzip.open(FIXTURES, "rt", encoding="utf-8") as f:
        base = [scene_from_dict(json.loads(line)["scene"]) for line in f if line.strip()]
    scenes, preds = [], {}
    for i in range(n):
        s = base[i % len(base)]
        s = dataclasses.replace(s, token=f"{s.token}#{i}", reference_trajectory=None if planner else s.reference_trajectory)
        scenes.append(s)
        preds[s.token] = {"poses": s.agent_trajectory.tolist(), "interval_length": 0.5}
    return scenes, preds


def rate(scorer: PDMScorer, scenes, preds) -> float:
    t = time.perf_counter()
    result = scorer.score(scenes, preds)
    elapsed = time.perf_counter() - t
    assert result.summary()["n_invalid"] == 0
    return len(scenes) / elapsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=240)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--planner", action="store_true", help="no reference trajectories: run the reference planner")
    args = ap.parse_args()
    scenes, preds = load(args.scenes, args.planner)
    print(f"{len(scenes)} scenes ({'reference planner' if args.planner else 'given reference trajectories'})")
    naive = rate(PDMScorer(chunk_size=1), scenes, preds)
    batched = rate(PDMScorer(chunk_size=32), scenes, preds)
    pooled = rate(PDMScorer(chunk_size=32, workers=args.workers), scenes, preds)
    with tempfile.TemporaryDirectory() as cache:
        rate(PDMScorer(chunk_size=32, cache_dir=cache), scenes, preds)  # fill the cache
        warm = rate(PDMScorer(chunk_size=32, cache_dir=cache), scenes, preds)
        warm_pool = rate(PDMScorer(chunk_size=32, cache_dir=cache, workers=args.workers), scenes, preds)
    rows = [("naive: one scene at a time, 1 process, no cache", naive),
            ("batched chunks of 32, 1 process", batched),
            (f"batched, {args.workers} worker processes", pooled),
            ("batched, disk cache warm, 1 process", warm),
            (f"batched, disk cache warm, {args.workers} workers", warm_pool)]
    for name, r in rows:
        print(f"{name:<50} {r:8.1f} scenes/s  ({r / naive:4.1f}x naive)")


if __name__ == "__main__":
    main()
