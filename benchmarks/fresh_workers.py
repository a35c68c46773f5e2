"""Where a fresh 2-worker ``PDMScorer.score()`` spends its CPU, against one process on the same scenes:
``python benchmarks/fresh_workers.py [--scenes 960] [--cold] [--repeat 5]``.

Each repeat runs, in this process, one in-process score (after a warm-up) and one fresh
``PDMScorer(workers=2)`` score of the same scenes (``bench_pdms.load``), and prints user and system CPU
and minor page faults of each (the workers' over their whole life, from /proc), the parent's CPU during
the 2-worker call (its own share of the chunks included), and per process and chunk: start and end (s after
``score()`` began), CPU, faults and the pickled size of the results (what a worker sends back). Linux only
(/proc, fork)."""

from __future__ import annotations

import argparse
import os
import pickle
import resource
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_pdms  # noqa: E402

from geovla_core import executors  # noqa: E402
from geovla_core.scoring import PDMScorer, pdms  # noqa: E402

_TICK = os.sysconf("SC_CLK_TCK")
_plain_worker = pdms._worker
_plain_map = executors.LocalExecutor.map
_LOG: list[tuple] = []


def _timed(fn, args: tuple):
    t0, r0 = time.time(), resource.getrusage(resource.RUSAGE_SELF)
    out = fn(args)
    t1, r1 = time.time(), resource.getrusage(resource.RUSAGE_SELF)
    cpu = r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime
    return (os.getpid(), t0, t1, cpu, r1.ru_minflt - r0.ru_minflt, len(pickle.dumps(out)), len(out)), out


def _timed_worker(args: tuple):
    return _timed(_plain_worker, args)


def _logging_map(self, fn, tasks, here=None):
    # this process's own share: its CPU includes the pool's threads receiving the worker's results meanwhile
    timed_here = None if here is None else (lambda args: _timed(here, args))
    for info, res in _plain_map(self, fn, tasks, here=timed_here):
        _LOG.append(info)
        yield res


def _proc(pid: int) -> tuple[float, float, int]:
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return int(f[11]) / _TICK, int(f[12]) / _TICK, int(f[7])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=960)
    ap.add_argument("--cold", action="store_true", help="no reference trajectories (PDM-Closed first)")
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    pdms._worker, executors.LocalExecutor.map = _timed_worker, _logging_map
    scenes, preds = bench_pdms.load(a.scenes, a.cold)
    PDMScorer().score(scenes, preds)
    print(f"load average at start: {os.getloadavg()}; {a.scenes} {'cold' if a.cold else 'given-reference'} scenes")
    one, two = [], []
    for rep in range(a.repeat):
        r0 = resource.getrusage(resource.RUSAGE_SELF)
        PDMScorer().score(scenes, preds)
        r1 = resource.getrusage(resource.RUSAGE_SELF)
        one.append((r1.ru_utime - r0.ru_utime, r1.ru_stime - r0.ru_stime, r1.ru_minflt - r0.ru_minflt))
        _LOG.clear()
        scorer = PDMScorer(workers=2)
        r0, t = resource.getrusage(resource.RUSAGE_SELF), time.time()
        scorer.score(scenes, preds)
        wall, r1 = time.time() - t, resource.getrusage(resource.RUSAGE_SELF)
        per = [_proc(p) for p in scorer.executor.worker_pids()]
        scorer.close()
        parent = r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime
        two.append((sum(p[0] for p in per), sum(p[1] for p in per), sum(p[2] for p in per), parent, wall))
        print(f"repeat {rep}: 1 process user {one[-1][0]:.3f} sys {one[-1][1]:.3f} faults {one[-1][2]} | "
              f"2 fresh workers user {two[-1][0]:.3f} sys {two[-1][1]:.3f} faults {two[-1][2]} "
              f"parent CPU {parent:.3f} wall {wall:.3f}")
        for pid in sorted({i[0] for i in _LOG}):
            rows = [i for i in _LOG if i[0] == pid]
            who = "this process" if pid == os.getpid() else "worker"
            print(f"  {who} {pid}: " + "; ".join(f"{k} scenes {t0 - t:.3f}-{t1 - t:.3f} s cpu {c:.3f} faults {f} "
                                                 f"results {b / 1e3:.0f} kB" for _, t0, t1, c, f, b, k in rows))
    m = lambda rows, i: statistics.median(r[i] for r in rows)  # noqa: E731
    print(f"median: 1 process user {m(one, 0):.3f} sys {m(one, 1):.3f} | 2 fresh workers user {m(two, 0):.3f} "
          f"sys {m(two, 1):.3f} faults {m(two, 2):.0f} parent {m(two, 3):.3f} wall {m(two, 4):.3f}")
    print(f"load average at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
