"""Scenes per second of scoring NAVSIM v1.1 metric caches (run: ``python benchmarks/bench_metric_cache.py``).

What ``geovla evaluate --metric-cache DIR --predictions submission.pkl`` does, timed in one process on one
core: read the submission, read every ``metric_cache.pkl`` (xz + allow-listed unpickling + conversion to
geovla types), score (PDM scorer, ``workers=1``). Default input: the 60 real caches and the submission in
``adapters/geovla-adapter-navsim/tests/data/navsim-metric-cache`` (written by NAVSIM v1.1's own code).

Printed as ratios against NAVSIM's recorded time for the same work (``tests/data/navsim-fixtures/README.md``:
NAVSIM's ``pdm_score()`` takes a median of ~0.05 s per scene on this kind of machine, one core, i.e. ~20
scenes/s, NOT counting its own cache loading), and against the end-to-end NAVSIM figure users report
(~1.8 scenes/s, ``shared/reference/navsim-pdms-v1.1.md``). The machine is shared: compare the ratios, and read
the load printed with them.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

DATA = Path(__file__).resolve().parents[1] / "adapters" / "geovla-adapter-navsim" / "tests" / "data" / "navsim-metric-cache"
NAVSIM_PDM_SCORE_S_PER_SCENE = 0.05  # median of NAVSIM v1.1 pdm_score() per scene, one core (fixtures README)
NAVSIM_END_TO_END_SCENES_PER_S = 1.8  # a reported mini-split run, caching + scoring (reference notes)


def run_once(cache: Path, submission: Path) -> dict[str, float]:
    from geovla_adapter_navsim.metric_cache import iter_metric_cache
    from geovla_adapter_navsim.submission import read_submission
    from geovla_core.scoring import PDMScorer

    t0 = time.perf_counter()
    predictions = read_submission(submission)
    scenes = [m.to_scoring_scene() for m in iter_metric_cache(cache)]
    t1 = time.perf_counter()
    result = PDMScorer(workers=1).score(scenes, predictions)
    t2 = time.perf_counter()
    summary = result.summary()
    assert summary["n_invalid"] == 0, summary["invalid"][:3]
    return {"n": len(scenes), "load": t1 - t0, "score": t2 - t1, "pdms": summary["score"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--metric-cache", type=Path, default=DATA / "metric_cache")
    ap.add_argument("--predictions", type=Path, default=DATA / "submission.pkl")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    run_once(args.metric_cache, args.predictions)  # warm-up: imports, first-call costs
    runs = [run_once(args.metric_cache, args.predictions) for _ in range(args.repeats)]
    n = runs[0]["n"]
    load = statistics.median(r["load"] for r in runs)
    score = statistics.median(r["score"] for r in runs)
    navsim = 1.0 / NAVSIM_PDM_SCORE_S_PER_SCENE
    print(f"{n} scenes, median of {args.repeats} runs, 1 process; load average {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} cores; PDMS {100 * runs[0]['pdms']:.2f}")
    print(f"{'stage':<34}{'s/scene':>10}{'scenes/s':>10}{'vs NAVSIM':>11}")
    for label, t, ref, ref_label in (
            ("read caches + submission", load, None, ""),
            ("score (simulate + metrics)", score, navsim, "pdm_score()"),
            ("read + score (geovla evaluate)", load + score, navsim, "pdm_score()"),
            ("read + score vs NAVSIM end to end", load + score, NAVSIM_END_TO_END_SCENES_PER_S, "end to end")):
        rate = n / t
        ratio = f"{rate / ref:9.1f}x" if ref else ""
        print(f"{label:<34}{t / n:10.4f}{rate:10.1f}{ratio:>11}  {ref_label}")
    print(f"NAVSIM reference: pdm_score() {NAVSIM_PDM_SCORE_S_PER_SCENE} s/scene ({navsim:.0f} scenes/s, without "
          f"loading its cache); end to end ~{NAVSIM_END_TO_END_SCENES_PER_S} scenes/s")


if __name__ == "__main__":
    main()
