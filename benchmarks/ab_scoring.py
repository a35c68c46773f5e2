"""Same-process A/B of scoring code against a git revision: ``python benchmarks/ab_scoring.py [--rev main]``.

The modules named by ``--modules`` (paths under ``geovla_core/``) are loaded as they were at ``--rev`` (``git
show``) under renamed module names inside the same package, so their relative imports resolve to this
tree; mode A binds their functions and classes wherever this tree's versions are bound (every loaded
``geovla_core`` module), mode B binds this tree's again. Both run in one process, interleaved, on the
same scenes (``bench_pdms.load``: the NAVSIM fixtures and distinct shifted repeats), so the ratio does not
move with the machine's load the way absolute rates do.

Printed:

* identity: every SceneScore field, its details and the simulated states of A and B, bit for bit, on the
  60 fixtures (given reference and cold) and on ``--check`` cold scenes;
* per mode, min over ``--repeat`` interleaved runs: CPU ms per cold scene in one process
  (``--inproc`` scenes; ``--inproc-given``: per given-reference scene as well), and for a fresh ``PDMScorer(workers=2)`` on ``--cold`` scenes its wall rate and
  scenes per CPU-second of the parent plus its workers; the ratio B / A of each.
"""

from __future__ import annotations

import argparse
import gc
import importlib.util
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_pdms  # noqa: E402


def load_old(rev: str, rel: str, loaded: dict | None = None):
    """``geovla_core/<rel>`` at ``rev`` (or ``<rev>/<rel>`` where ``rev`` is a directory: a variant under
    test) as module ``geovla_core.<pkg>._ab_old_<name>``. ``loaded``: ``{module name: old module}`` of those
    loaded before it, which its imports then get (a name removed since ``rev`` still imports)."""
    if Path(rev).is_dir():
        src = (Path(rev) / rel).read_text()
    else:
        src = subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:geovla_core/{rel}"], check=True,
                             capture_output=True, text=True).stdout
    pkg = "geovla_core." + ".".join(Path(rel).parent.parts)
    name = f"{pkg}._ab_old_{Path(rel).stem}"
    path = Path(tempfile.mkdtemp(prefix="ab_")) / Path(rel).name
    path.write_text(src)
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    saved = {k: sys.modules.get(k) for k in loaded or {}}
    sys.modules.update(loaded or {})
    try:
        spec.loader.exec_module(mod)
    finally:
        sys.modules.update(saved)
    return mod


class Swap:
    """Bindings of this tree's objects (functions, classes) and their counterparts at the old revision."""

    def __init__(self, pairs: list[tuple[object, object]]):
        self.sites = []  # (module, attribute, new object, old object)
        objs = {}
        for new_mod, old_mod in pairs:
            objs.update({id(v): (v, getattr(old_mod, k)) for k, v in vars(new_mod).items()
                         if callable(v) and getattr(v, "__module__", None) == new_mod.__name__ and hasattr(old_mod, k)})
        for m in list(sys.modules.values()):
            if getattr(m, "__name__", "").startswith("geovla_core") and "._ab_old_" not in m.__name__:
                for k, v in list(vars(m).items()):
                    if id(v) in objs:
                        self.sites.append((m, k, *objs[id(v)]))
        for _, old_mod in pairs:  # the old modules' imports of each other (resolved to this tree's): old for good
            for k, v in list(vars(old_mod).items()):
                if id(v) in objs:
                    setattr(old_mod, k, objs[id(v)][1])

    def use(self, old: bool) -> None:
        for m, k, new, prev in self.sites:
            setattr(m, k, prev if old else new)


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return np.float64(a).tobytes() == np.float64(b).tobytes()
    return a == b


def identical(swap: Swap, scenes, preds, workers: int = 1) -> tuple[int, int]:
    out = []
    for old in (True, False):
        swap.use(old)
        from geovla_core.scoring import PDMScorer  # after the swap: the class of this mode

        with PDMScorer(keep_states=True, workers=workers) as scorer:
            out.append(scorer.score(scenes, preds).scenes)
    swap.use(False)
    same = sum(_same(vars(a), vars(b)) for a, b in zip(*out))
    return same, len(scenes)


def _cpu_of(pids):
    return bench_pdms._cpu_of(pids)


def run_inproc(scenes, preds) -> float:
    from geovla_core.scoring import PDMScorer

    c = time.process_time()
    r = PDMScorer().score(scenes, preds)
    assert r.summary()["n_invalid"] == 0
    return 1e3 * (time.process_time() - c) / len(scenes)


def run_child(jobs) -> tuple[float, float, int]:
    """One chunk scored in a freshly forked child of this (warmed) process, as a fresh worker scores it:
    ``(user CPU s, system CPU s, minor page faults)`` of the chunk in the child."""
    from geovla_core.scoring.pdms import score_chunk

    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        try:
            gc.freeze()  # as the local executor's worker start does
            a = resource.getrusage(resource.RUSAGE_SELF)
            score_chunk(jobs, memo={})
            b = resource.getrusage(resource.RUSAGE_SELF)
            os.write(w, f"{b.ru_utime - a.ru_utime} {b.ru_stime - a.ru_stime} {b.ru_minflt - a.ru_minflt}".encode())
        finally:
            os._exit(0)
    os.close(w)
    os.waitpid(pid, 0)
    u, s, f = os.read(r, 200).split()
    os.close(r)
    return float(u), float(s), int(f)


def run_fresh(scenes, preds, workers: int) -> tuple[float, float]:
    from geovla_core.scoring import PDMScorer

    with PDMScorer(workers=workers) as scorer:
        rate, cpu = bench_pdms.timed(scorer, scenes, preds)
    return rate, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", default="main", help="git revision of A, or a directory holding A's files (scoring/...)")
    ap.add_argument("--modules", default="scoring/drivable.py,scoring/simulation.py",
                    help="comma-separated, each before the modules that import it")
    ap.add_argument("--check", type=int, default=300, help="cold scenes compared bit for bit (0: skip)")
    ap.add_argument("--inproc", type=int, default=240, help="cold scenes of the in-process runs (0: skip)")
    ap.add_argument("--inproc-given", type=int, default=0,
                    help="given-reference scenes of in-process runs as well (0: skip)")
    ap.add_argument("--cold", type=int, default=120, help="cold scenes of the fresh-workers runs (0: skip)")
    ap.add_argument("--given", type=int, default=0,
                    help="given-reference scenes of fresh-workers runs as well (0: skip)")
    ap.add_argument("--child", type=int, default=60,
                    help="cold scenes of the forked-child runs (a fresh worker's share of --cold; 0: skip)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--ballast", type=int, default=0,
                    help="given-reference scenes loaded and scored in this process before the timed runs (0: none)")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    import importlib

    from geovla_core.scoring import PDMScorer  # noqa: F401 - the scorer's modules loaded before the bindings are collected
    import geovla_core.scoring.engine  # noqa: F401
    import geovla_core.scoring.reference_planner  # noqa: F401

    pairs, loaded = [], {}
    for rel in [m.strip() for m in args.modules.split(",") if m.strip()]:  # a module before those importing it
        new = importlib.import_module("geovla_core." + rel[:-3].replace("/", "."))
        pairs.append((new, load_old(args.rev, rel, loaded)))
        loaded[new.__name__] = pairs[-1][1]
    swap = Swap(pairs)
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())} ({os.cpu_count()} CPUs); "
          f"A = {args.modules} at {args.rev}, B = this tree; {len(swap.sites)} bindings swapped")
    fx_scenes, fx_preds = bench_pdms.load(60, cold=False)
    print("identical, fixtures given reference: %d/%d" % identical(swap, fx_scenes, fx_preds))
    fx_scenes, fx_preds = bench_pdms.load(60, cold=True)
    print("identical, fixtures cold: %d/%d" % identical(swap, fx_scenes, fx_preds))
    if args.check:
        check = bench_pdms.load(args.check, True)
        print("identical, %d distinct cold scenes: %d/%d" % ((args.check,) + identical(swap, *check)))
        print("identical, %d distinct cold scenes through %d fresh workers: %d/%d"
              % ((args.check, args.workers) + identical(swap, *check, workers=args.workers)))
    if args.ballast:  # as bench_pdms.py's cold rows run: after its given-reference rows, in the same process
        from geovla_core.scoring import PDMScorer

        ballast = bench_pdms.load(args.ballast, False)
        PDMScorer().score(*ballast)
    results = {old: {"inproc": [], "inproc_given": [], "fresh": [], "given": [], "child": []} for old in (True, False)}
    given = bench_pdms.load(args.given, False) if args.given else None
    inproc = bench_pdms.load(args.inproc, True) if args.inproc else None
    inproc_given = bench_pdms.load(args.inproc_given, False) if args.inproc_given else None
    cold = bench_pdms.load(args.cold, True) if args.cold else None
    child = None
    if args.child:
        from geovla_core.scoring.pdms import _Job

        scenes, preds = bench_pdms.load(args.child, True)
        child = [_Job(s, preds[s.token]) for s in scenes]
    for _ in range(args.repeat):
        for old in (True, False):
            swap.use(old)
            if inproc:
                results[old]["inproc"].append(run_inproc(*inproc))
            if inproc_given:
                results[old]["inproc_given"].append(run_inproc(*inproc_given))
            if child:
                run_inproc(*bench_pdms.load(args.child, True))  # this process warmed by the same code first
                results[old]["child"].append(run_child(child))
            if cold:
                results[old]["fresh"].append(run_fresh(*cold, args.workers))
            if given:
                results[old]["given"].append(run_fresh(*given, args.workers))
    swap.use(False)
    if inproc:
        a, b = min(results[True]["inproc"]), min(results[False]["inproc"])
        print(f"in process, {args.inproc} cold scenes, CPU ms/scene (min of {args.repeat}): A {a:.3f}  B {b:.3f}  "
              f"A/B {a / b:.3f}")
    if inproc_given:
        a, b = min(results[True]["inproc_given"]), min(results[False]["inproc_given"])
        print(f"in process, {args.inproc_given} given-reference scenes, CPU ms/scene (min of {args.repeat}): "
              f"A {a:.3f}  B {b:.3f}  A/B {a / b:.3f}")
    if child:
        for i, what in ((0, "user s"), (1, "system s"), (2, "minor faults")):
            a = min(r[i] for r in results[True]["child"])
            b = min(r[i] for r in results[False]["child"])
            print(f"forked child, {args.child} cold scenes, {what} (min of {args.repeat}): A {a:.3f}  B {b:.3f}  "
                  f"A/B {a / b:.3f}" if i < 2 else f"forked child, {args.child} cold scenes, {what} (min of "
                  f"{args.repeat}): A {a}  B {b}  A/B {a / b:.3f}")
        a = min(r[0] + r[1] for r in results[True]["child"])
        b = min(r[0] + r[1] for r in results[False]["child"])
        print(f"forked child, {args.child} cold scenes, user + system s (min of {args.repeat}): A {a:.3f}  B {b:.3f}  "
              f"A/B {a / b:.3f}")
    for key, ran, scenes in (("fresh", cold, f"{args.cold} cold"), ("given", given, f"{args.given} given-reference")):
        if not ran:
            continue
        for i, what in ((0, "wall scenes/s"), (1, "scenes/CPU-s")):
            a = max(r[i] for r in results[True][key])
            b = max(r[i] for r in results[False][key])
            print(f"fresh {args.workers} workers, {scenes} scenes, {what} (best of {args.repeat}): "
                  f"A {a:.1f}  B {b:.1f}  B/A {b / a:.3f}")
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
