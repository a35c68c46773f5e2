"""PDM scorer throughput on this machine: ``python benchmarks/bench_pdms.py [--scenes 960] [--cold 120] [--repeat K] [--own-process]``.

Scenes: the 60 NAVSIM v1.1 reference scenes (tests/data/navsim-fixtures), repeated under new tokens with
the whole scene shifted by a few centimetres per repeat and the prediction changed slightly, so every
scene is distinct (no content-keyed memo can skip a repeat).
Printed, all measured in this process (compare ratios; absolute rates move with the machine's load,
which is printed too):

* the fixture match count: scenes whose seven metrics (NC, DAC, DDC, TTC, C, EP, PDMS) all equal
  NAVSIM's own scorer's, through the same batch scorer that is timed, in process and with a worker process;
* scenes/s for the given-reference path (reference trajectories given, as a NAVSIM metric cache gives
  them) and the cold path (no reference: the built-in PDM-Closed runs first), each for the baseline (one
  scene at a time, in process), the batched scorer in 1 process, and with ``--workers 2`` (2 processes:
  this one scores one share of the chunks, a forked worker the other; first call of a fresh scorer, the
  worker's start included; second call on the same scorer, the worker and the memos of each scene's
  reference metrics warm, so that row does less work per scene), with the ratio to the baseline and to
  NAVSIM's recorded 0.05 s per scene on one core (20/s);
* scenes per CPU-second (this process and its worker processes together; load-independent, unlike wall
  time): on N idle cores a row with N processes runs at up to N times its CPU rate;
* the scorer's peak RSS for 10,000 given-reference scenes, in a fresh process (``--rss-scenes``).
"""

from __future__ import annotations

import argparse
import dataclasses
import gzip
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

FIXTURES = Path(__file__).resolve().parent.parent / "tests" / "data" / "navsim-fixtures" / "scenes.jsonl.gz"
NAVSIM_S_PER_SCENE = 0.05  # NAVSIM v1.1 pdm_score(), median per scene on one core (fixtures README)
KEYS = {"nc": "no_at_fault_collisions", "dac": "drivable_area_compliance", "ddc": "driving_direction_compliance",
        "ttc": "time_to_collision_within_bound", "comfort": "comfort", "ep": "ego_progress", "score": "score"}


def records() -> list[dict]:
    with gzip.open(FIXTURES, "rt", encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]


def distinct_copy(s, r: int):
    """Repeat ``r`` of fixture scene ``s`` under a new token, with different content: the whole scene
    (map, centreline, ego, objects, reference) shifted by a few centimetres per repeat, so no memo or cache
    keyed on scene content can let a repeat skip work (repeat 0 is the fixture itself)."""
    if r == 0:
        return dataclasses.replace(s, token=f"{s.token}#0")
    d = np.array([0.0137 * r, -0.0091 * r])

    def shift(a):
        a = np.array(a, dtype=np.float64)
        a[..., :2] += d
        return a

    polygons = tuple(dataclasses.replace(p, exterior=shift(p.exterior), interiors=tuple(shift(i) for i in p.interiors))
                     for p in s.polygons)
    tracks = tuple(dataclasses.replace(t, states=shift(t.states)) for t in s.tracks)
    ego = dataclasses.replace(s.ego, x=s.ego.x + d[0], y=s.ego.y + d[1])
    ref = None if s.reference_trajectory is None else shift(s.reference_trajectory)
    return dataclasses.replace(s, token=f"{s.token}#{r}", polygons=polygons, tracks=tracks, ego=ego,
                               centerline=shift(s.centerline), reference_trajectory=ref)


def load(n: int, cold: bool):
    """``n`` scenes: the fixtures, then distinct shifted repeats (:func:`distinct_copy`); each prediction is
    the fixture's agent trajectory with a small repeat-dependent change of its poses."""
    from geovla_core.scoring import scene_from_dict

    base = [scene_from_dict(r["scene"]) for r in records()]
    scenes, preds = [], {}
    for i in range(n):
        r = i // len(base)
        s = distinct_copy(base[i % len(base)], r)
        if cold:
            s = dataclasses.replace(s, reference_trajectory=None)
        scenes.append(s)
        poses = np.array(s.agent_trajectory, dtype=np.float64)
        poses[:, 0] += 1e-3 * r * np.arange(1, len(poses) + 1) / len(poses)  # up to r mm further at the end
        preds[s.token] = {"poses": poses.tolist(), "interval_length": 0.5}
    return scenes, preds


def fixture_matches(workers: int = 1) -> tuple[int, int]:
    from geovla_core.scoring import PDMScorer, scene_from_dict

    recs = records()
    scenes = [scene_from_dict(r["scene"]) for r in recs]
    preds = {s.token: {"poses": s.agent_trajectory.tolist(), "interval_length": 0.5} for s in scenes}
    with PDMScorer(workers=workers, chunk_size=16 if workers > 1 else 128) as scorer:  # several chunks per worker
        result = scorer.score(scenes, preds)
    ok = sum(all(s.valid and abs(getattr(s, k) - r["navsim"][v]) < 1e-12 for k, v in KEYS.items())
             for s, r in zip(result.scenes, recs))
    return ok, len(recs)


def _cpu_of(pids: list[int]) -> float:
    """CPU seconds (user + system) used so far by the processes ``pids`` (Linux /proc; 0 elsewhere)."""
    total = 0.0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return total


def timed(scorer, scenes, preds) -> tuple[float, float]:
    """``(scenes per wall second, scenes per CPU second)``, the CPU of this process (all its threads) plus
    that of the scorer's worker processes over the call (forked during a fresh scorer's first call, so
    their whole life): the CPU rate does not move with the machine's load the way wall time does."""
    workers_before = _cpu_of(scorer.executor.worker_pids()) if scorer.workers > 1 else 0.0
    t, c = time.perf_counter(), time.process_time()
    result = scorer.score(scenes, preds)
    dt, dc = time.perf_counter() - t, time.process_time() - c
    if scorer.workers > 1:
        dc += _cpu_of(scorer.executor.worker_pids()) - workers_before
    assert result.summary()["n_invalid"] == 0
    return len(scenes) / dt, len(scenes) / dc


def rates(n: int, cold: bool, workers: int) -> list[tuple[str, tuple[float, float]]]:
    from geovla_core.scoring import PDMScorer

    scenes, preds = load(n, cold)
    rows = [("baseline: one scene at a time, in process", timed(PDMScorer(chunk_size=1), scenes, preds)),
            ("batched, 1 process", timed(PDMScorer(), scenes, preds))]
    with PDMScorer(workers=workers) as scorer:
        rows.append((f"batched, {workers} processes, fresh scorer (pool start incl.)", timed(scorer, scenes, preds)))
        rows.append((f"batched, {workers} processes, same scorer again (warm)", timed(scorer, scenes, preds)))
    return rows


def print_path(label: str, n: int, cold: bool, workers: int, repeat: int) -> None:
    """One path's rows; with ``repeat`` > 1 each row's median over that many runs (fresh scorers every run)
    and the range of the wall rate, since one run on a shared machine can be off by tens of per cent."""
    runs = [rates(n, cold, workers) for _ in range(repeat)]
    names = [name for name, _ in runs[0]]
    med = [(float(np.median([r[i][1][0] for r in runs])), float(np.median([r[i][1][1] for r in runs])))
           for i in range(len(names))]
    lo_hi = [(min(r[i][1][0] for r in runs), max(r[i][1][0] for r in runs)) for i in range(len(names))]
    base = med[0][0]
    navsim = 1.0 / NAVSIM_S_PER_SCENE
    print(f"-- {label}, {n} scenes" + (f" (median of {repeat} runs; wall range)" if repeat > 1 else ""))
    for name, (r, cpu), (lo, hi) in zip(names, med, lo_hi):
        spread = f"  [{lo:.1f}-{hi:.1f}]" if repeat > 1 else ""
        print(f"{'  ' + name:<62}{r:10.1f}{r / base:12.2f}{r / navsim:10.1f}{cpu:14.1f}{spread}")


def rss_child(n: int) -> None:
    from geovla_core.scoring import PDMScorer

    scenes, preds = load(n, cold=False)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t = time.perf_counter()
    result = PDMScorer().score(scenes, preds)
    dt = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"n": n, "loaded_kib": before, "peak_kib": peak, "valid": result.summary()["n_valid"],
                      "rate": n / dt}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=960, help="given-reference scenes per run")
    ap.add_argument("--cold", type=int, default=120, help="cold-path scenes per run (0: skip)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rss-scenes", type=int, default=10000, help="scenes of the peak-RSS run (0: skip)")
    ap.add_argument("--repeat", type=int, default=1, help="runs per path; > 1 prints each row's median and range")
    ap.add_argument("--own-process", action="store_true",
                    help="measure each path in a fresh process holding only its scenes (by default the cold "
                         "path runs in the process that has just scored the given-reference scenes)")
    ap.add_argument("--rss-child", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--path-child", default="", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    if args.rss_child:
        rss_child(args.rss_child)
        return
    if args.path_child:
        label, n, cold = json.loads(args.path_child)
        print_path(label, n, cold, args.workers, args.repeat)
        return
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())} ({os.cpu_count()} CPUs)")
    ok, total = fixture_matches()
    ok_w, _ = fixture_matches(args.workers)
    print(f"NAVSIM fixtures: {ok}/{total} scenes with all 7 metrics identical to NAVSIM v1.1's scorer "
          f"(in process; {ok_w}/{total} with --workers {args.workers}: this process and {args.workers - 1} worker process(es))")
    navsim = 1.0 / NAVSIM_S_PER_SCENE
    print(f"\n{'path / configuration':<62}{'scenes/s':>10}{'x baseline':>12}{'x NAVSIM':>10}{'scenes/CPU-s':>14}")
    print(f"{'NAVSIM v1.1 pdm_score (recorded 0.05 s/scene, 1 core)':<62}{navsim:10.1f}{'':>12}{1.0:10.1f}{navsim:14.1f}")
    paths = [("given reference", args.scenes, False)] + ([("cold (PDM-Closed)", args.cold, True)] if args.cold else [])
    for label, n, cold in paths:
        if args.own_process:  # a process holding only this path's scenes, as `geovla evaluate` on them would be
            sys.stdout.flush()
            subprocess.run([sys.executable, __file__, "--path-child", json.dumps([label, n, cold]),
                            "--workers", str(args.workers), "--repeat", str(args.repeat)], check=True)
        else:
            print_path(label, n, cold, args.workers, args.repeat)
    if args.rss_scenes:
        out = subprocess.run([sys.executable, __file__, "--rss-child", str(args.rss_scenes)], capture_output=True,
                             text=True, check=True).stdout
        m = json.loads(out.strip().splitlines()[-1])
        print(f"\npeak RSS scoring {m['n']} given-reference scenes in one process: {m['peak_kib'] / 1024:.0f} MiB "
              f"({m['loaded_kib'] / 1024:.0f} MiB with the scenes loaded, +{(m['peak_kib'] - m['loaded_kib']) / 1024:.0f} "
              f"MiB while scoring; {m['rate']:.0f} scenes/s)")
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
