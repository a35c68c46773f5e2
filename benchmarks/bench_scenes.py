"""Scene-building speed of the current code against a baseline implementation, measured in one run.

    python benchmarks/bench_scenes.py [--n 2000] [--workers 2] [--baseline a99a3d3] [--draws 10] [--no-cli]
        [--repeat 1] [--no-stages]

The baseline is ``geovla_core/scenes`` as it was at ``--baseline`` (default: main just before the batched
simulation and the vectorised renderer), taken from the git history into a temporary package and imported
beside the current one. Printed:

* per stage, on one core in this process: CPU ms per generated scene (draw + simulate + assemble) and per
  rendered image, baseline and current, their ratio, and whether both give the same scenes and pixels;
* the end-to-end build of ``--n`` scenes with ``--workers`` processes, each implementation in a fresh
  Python process (``--repeat`` times, baseline and current alternating; medians and ranges): wall s, CPU s
  (process + children, user + system) and the ratios, and whether the two datasets are byte-identical
  (``scenes.jsonl``, ``manifest.json``, every image);
* the ``geovla scenes build`` command itself (same arguments, ``--repeat`` times), wall and CPU;
* the load average before and after, since the machine may be shared.
"""

from __future__ import annotations

import argparse
import filecmp
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEFAULT_BASELINE = "a99a3d3"
BASE_PKG = "geovla_scenes_baseline"

# builds one dataset in a fresh process with the current (``geovla_core.scenes``) or the baseline package
RUNNER = r"""
import sys, warnings
warnings.simplefilter("ignore")
pkg, out, n, workers, base_dir = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
if pkg != "geovla_core.scenes":
    sys.path.insert(0, base_dir)
    import importlib
    from geovla_core.scenes.scene import bundled_maps_dir
    importlib.import_module(pkg + ".scene").bundled_maps_dir = bundled_maps_dir  # bundled: map refs as today
import importlib
build = importlib.import_module(pkg + ".build")
build.build_dataset(build.BuildConfig(n=n, seed=0, workers=workers), out, overwrite=True)
"""


def extract_baseline(commit: str, into: Path) -> None:
    """``geovla_core/scenes`` at ``commit`` as the package ``geovla_scenes_baseline`` under ``into``."""
    tar = subprocess.run(["git", "-C", str(REPO), "archive", commit, "geovla_core/scenes"], check=True,
                         capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=tar, check=True)
    (into / "geovla_core" / "scenes").rename(into / BASE_PKG)
    (into / "geovla_core").rmdir()  # an empty folder of that name would shadow the installed geovla_core
    for f in (into / BASE_PKG).rglob("*.py"):  # its imports of the rest of the core (``from ..x``) go to the installed one
        f.write_text(re.sub(r"^(\s*)from \.\.(\w*)", lambda m: f"{m[1]}from geovla_core{'.' if m[2] else ''}{m[2]}",
                            f.read_text(), flags=re.M))


def children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(cmd: list[str]) -> tuple[float, float]:
    """(wall s, CPU s of the command and everything it waited for)."""
    c0, t0 = children_cpu(), time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    wall, cpu = time.perf_counter() - t0, children_cpu() - c0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd[:4])} ... failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return wall, cpu


def same_dataset(a: Path, b: Path) -> tuple[bool, str]:
    for name in ("scenes.jsonl", "manifest.json"):
        if not filecmp.cmp(a / name, b / name, shallow=False):
            return False, f"{name} differs"
    ia, ib = sorted(os.listdir(a / "front")), sorted(os.listdir(b / "front"))
    if ia != ib:
        return False, "image file names differ"
    bad = [f for f in ia if not filecmp.cmp(a / "front" / f, b / "front" / f, shallow=False)]
    return (not bad), (f"{len(bad)} of {len(ia)} images differ" if bad else f"all {len(ia)} images identical")


def stages(base, draws: int) -> None:
    """Generation and rendering on one core, baseline vs current, on the same draws."""
    import zlib

    from geovla_core.scenes.build import _generated, bundled_map_files, render_scene
    from geovla_core.scenes.camera import Camera
    from geovla_core.scenes.generated import GeneratorConfig
    from geovla_core.scenes.scene import MapRef, load_map_cached

    bgen, bbuild, bscene, bcam = base
    maps = bundled_map_files()
    rmaps = [load_map_cached(str(p)) for p in maps]
    brmaps = [bscene.load_map_cached(str(p)) for p in maps]
    idx = list(range(draws))
    cpu = {"gen_base": 0.0, "gen_new": 0.0, "ren_base": 0.0, "ren_new": 0.0}
    n_scenes = n_images = 0
    same_scenes = same_pixels = True
    cam, camb = Camera(), bcam.Camera()
    for p, m, bm in zip(maps, rmaps, brmaps):
        ref = MapRef.for_file(p, m.name)
        key = zlib.crc32(m.name.encode())
        warm = _generated(m, ref, p.stem, 99, [0], GeneratorConfig(), "")[0]  # per-map set-up, both packages
        render_scene(warm, m, cam)
        bbuild.render_scene(warm, bm, camb)
        bgen.generate_scene(bm, ref, "warm", np.random.default_rng(99))
        t0 = time.process_time()
        if hasattr(bbuild, "_generated"):  # the baseline builder's own chunk function
            old = bbuild._generated(bm, ref, p.stem, 0, idx, bgen.GeneratorConfig(), "")
        else:  # a builder before it: one draw after another until one succeeds
            old = []
            for j in idx:
                for attempt in range(bbuild.MAX_ATTEMPTS):
                    rng = np.random.default_rng(np.random.SeedSequence([0, key, j, attempt]))
                    sc = bgen.generate_scene(bm, ref, f"{p.stem}-gen-{j:06d}", rng)
                    if sc is not None:
                        old.append(sc)
                        break
        t1 = time.process_time()
        new = _generated(m, ref, p.stem, 0, idx, GeneratorConfig(), "")
        t2 = time.process_time()
        cpu["gen_base"] += t1 - t0
        cpu["gen_new"] += t2 - t1
        n_scenes += len(new)
        same_scenes &= [s.to_record(None) for s in old] == [s.to_record(None) for s in new]
        for so, sn in zip(old, new) if len(old) == len(new) else ():
            t0 = time.process_time()
            a = bbuild.render_scene(so, bm, camb).image
            t1 = time.process_time()
            b = render_scene(sn, m, cam).image
            t2 = time.process_time()
            cpu["ren_base"] += t1 - t0
            cpu["ren_new"] += t2 - t1
            n_images += 1
            same_pixels &= bool(np.array_equal(a, b))
    print(f"-- stages on one core ({len(maps)} maps x {draws} scenes; CPU ms per scene, this process)")
    print(f"{'stage':34s} {'baseline':>9s} {'current':>9s} {'x faster':>9s}  same output")
    for name, key, n, same in (("generate (draw+simulate+assemble)", "gen", n_scenes, same_scenes),
                               ("render front image", "ren", n_images, same_pixels)):
        b, c = 1000 * cpu[f"{key}_base"] / max(n, 1), 1000 * cpu[f"{key}_new"] / max(n, 1)
        print(f"{name:34s} {b:9.2f} {c:9.2f} {b / max(c, 1e-9):9.2f}  {same}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=2000, help="scenes in the end-to-end builds")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--baseline", default=DEFAULT_BASELINE, help="git commit of the baseline implementation")
    ap.add_argument("--draws", type=int, default=10, help="scenes per map in the per-stage comparison")
    ap.add_argument("--no-cli", action="store_true", help="skip timing the geovla CLI command")
    ap.add_argument("--repeat", type=int, default=1, help="end-to-end builds of each implementation, alternating")
    ap.add_argument("--no-stages", action="store_true", help="skip the per-stage comparison")
    ap.add_argument("--keep", default=None, help="folder to keep the built datasets in (default: temporary)")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    work = Path(args.keep or tempfile.mkdtemp(prefix="geovla-bench-scenes-"))
    work.mkdir(parents=True, exist_ok=True)
    base_dir = work / "baseline-src"
    shutil.rmtree(base_dir, ignore_errors=True)
    base_dir.mkdir()
    extract_baseline(args.baseline, base_dir)
    sys.path.insert(0, str(base_dir))
    import importlib

    from geovla_core.scenes.scene import bundled_maps_dir

    bscene = importlib.import_module(f"{BASE_PKG}.scene")
    bscene.bundled_maps_dir = bundled_maps_dir
    base = tuple(importlib.import_module(f"{BASE_PKG}.{m}") for m in ("generated", "build", "scene", "camera"))
    load0 = os.getloadavg()
    print(f"baseline: geovla_core/scenes at {args.baseline}; current: {REPO}; load average {load0[0]:.2f} "
          f"(1 min), {os.cpu_count()} CPUs, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}")
    if not args.no_stages:
        stages(base, args.draws)

    print(f"-- end-to-end build: {args.n} scenes, {args.workers} workers, each in a fresh process"
          + (f"; {args.repeat} alternating runs each, median [range]" if args.repeat > 1 else ""))
    rows: dict[str, list[tuple[float, float]]] = {"baseline": [], "current": []}
    for _ in range(args.repeat):  # alternating, so that a change of load hits both alike
        for label, pkg in (("baseline", BASE_PKG), ("current", "geovla_core.scenes")):
            out = work / label
            shutil.rmtree(out, ignore_errors=True)  # each build into a new folder (no old dataset to remove)
            rows[label].append(timed([sys.executable, "-c", RUNNER, pkg, str(out), str(args.n), str(args.workers),
                                      str(base_dir)]))
    same, how = same_dataset(work / "baseline", work / "current")
    med = {k: (float(np.median([w for w, _ in v])), float(np.median([c for _, c in v]))) for k, v in rows.items()}
    print(f"{'':10s} {'wall s':>8s} {'CPU s':>8s} {'scenes/s':>9s}")
    for label, runs in rows.items():
        w, c = med[label]
        span = (f"  [{min(r[0] for r in runs):.1f}-{max(r[0] for r in runs):.1f}] wall, "
                f"[{min(r[1] for r in runs):.1f}-{max(r[1] for r in runs):.1f}] CPU") if len(runs) > 1 else ""
        print(f"{label:10s} {w:8.1f} {c:8.1f} {args.n / w:9.1f}{span}")
    (wb, cb), (wc, cc) = med["baseline"], med["current"]
    print(f"ratio baseline/current: wall {wb / wc:.2f}x, CPU {cb / cc:.2f}x; datasets byte-identical: {same} ({how})")
    if not args.no_cli:
        geovla = shutil.which("geovla") or str(Path(sys.executable).with_name("geovla"))
        cmd = [geovla, "scenes", "build", "--n", str(args.n), "--workers", str(args.workers), "--out",
               str(work / "cli"), "--overwrite"]
        runs = []
        for _ in range(args.repeat):
            shutil.rmtree(work / "cli", ignore_errors=True)
            runs.append(timed(cmd) + (os.getloadavg()[0],))
        w, c = float(np.median([r[0] for r in runs])), float(np.median([r[1] for r in runs]))
        each = "; ".join(f"{r[0]:.1f} s / {r[1]:.1f} CPU-s at load {r[2]:.2f}" for r in runs)
        print(f"geovla scenes build --n {args.n} --workers {args.workers}: {w:.1f} s wall, {c:.1f} s CPU"
              + (f" (median of {len(runs)}: {each})" if len(runs) > 1 else "")
              + " (goal: 2000 scenes < 20 s wall on 2 cores)")
    load1 = os.getloadavg()
    print(f"load average after: {load1[0]:.2f} (1 min); datasets in {work}" if args.keep else
          f"load average after: {load1[0]:.2f} (1 min)")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
