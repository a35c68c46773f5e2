"""Geo-QA generation throughput: samples per second for the static and the dynamic kind.

The paper's GPT-5.4 route takes seconds per sample; the built-in generators answer from the map
queries. By default the scenes are ego poses sampled on the drivable lanes of the bundled maps (other
sampled poses stand in as agents, so the dynamic kind has traffic); with ``--scenes DIR`` a planning-
scene dataset is used instead. Reported: sampling + answering (``qa``) and the full build with the
JPEG images written (``build``).

    python benchmarks/bench_qa.py [--n 1000] [--scenes-per-map 60] [--scenes DIR]
    python benchmarks/bench_qa.py --probe QA_DIR   # probe sanity: own answers vs shuffled answers
    python benchmarks/bench_qa.py --cli [--scenes DIR] [--baseline-rev REV] [--scale 1,2,5] [--frames 100000]

``--cli`` times ``geovla qa build --n 3000`` (each run a fresh interpreter, CPU = user + sys of the
process and its workers) against the previous implementation (``--baseline-rev``, exported with
``git archive`` and run the same way from its own ``PYTHONPATH``), checks the outputs are byte-identical,
and then measures scaled builds: the scene dataset tiled ``k`` times under new tokens (same scenes, so
the same work per frame; n = 1.5 samples per frame), per-frame CPU, peak memory, and the 100,000-frame
figure extrapolated linearly from the largest measured run; ``--frames 100000`` measures that size instead
(the dataset tiled as often as needed, then cut to exactly that many frames; the same scenes repeated, so the
same work per frame as real distinct frames of these maps). The 3,000-sample table has a row for the CLI's
default (``--workers auto``). Without ``--scenes`` it first builds 2,000 scenes with ``geovla scenes build``
(not timed).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
# runs the CLI in-process, then reports whether torch got imported (on stderr, after the command's output)
RUN = ("import sys; from geovla_core.cli.main import main; sys.argv = ['geovla'] + sys.argv[1:]\n"
       "try:\n    rc = main()\nexcept SystemExit as e:\n    rc = e.code\n"
       "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')]\n"
       "import geovla_core; print('CODE', geovla_core.__file__, file=sys.stderr)\n"
       "print('TORCH', 'torch' in sys.modules, 'HWM', hwm[0].split()[1] if hwm else 0, file=sys.stderr); sys.exit(rc)")


def pose_scenes(per_map: int, seed: int):
    from geovla_core.maps import load_map
    from geovla_core.maps.samples import sample_maps
    from geovla_core.qa.scene import AgentState, QAScene

    rng = np.random.default_rng(seed)
    image = rng.integers(0, 255, (128, 256, 3), dtype=np.uint8)
    scenes = []
    for path in sample_maps():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rmap = load_map(path)
        lanes = [lane for lane in rmap.lanes.values() if lane.drivable and lane.length > 5.0]
        if not lanes:
            continue
        poses = []
        for _ in range(per_map * 3):
            lane = lanes[int(rng.integers(len(lanes)))]
            s = float(rng.uniform(0.0, lane.length))
            p = lane.point_at(s)
            poses.append((float(p[0]), float(p[1]), float(lane.heading_at(s))))
        for i in range(per_map):
            others = [poses[per_map + (i * 2 + k) % (2 * per_map)] for k in range(2)]
            agents = [AgentState(f"a{k}", "car", (x, y), h, (8.0 * np.cos(h), 8.0 * np.sin(h)))
                      for k, (x, y, h) in enumerate(others)]
            scenes.append(QAScene(f"{path.stem}_{i:04d}", rmap, poses[i], velocity=(float(rng.uniform(0, 15)), 0.0),
                                  agents=agents, image=image))
    return scenes


def probe_check(path: str, seed: int) -> None:
    """Probe scores of a dataset's own answers, of all answers shuffled, and shuffled within categories."""
    from geovla_core.qa.probe import probe
    from geovla_core.qa.records import read_records

    recs = read_records(path, check_images=False)
    rng = np.random.default_rng(seed)
    own = {r.id: r.answer for r in recs}
    perm = rng.permutation(len(recs))
    shuffled = {r.id: recs[int(j)].answer for r, j in zip(recs, perm)}
    within: dict[str, str] = {}
    by_cat: dict[str, list] = {}
    for r in recs:
        by_cat.setdefault(r.category, []).append(r)
    for group in by_cat.values():
        for r, j in zip(group, rng.permutation(len(group))):
            within[r.id] = group[int(j)].answer
    t0 = time.perf_counter()
    results = {name: probe(recs, ans) for name, ans in (("own", own), ("shuffled", shuffled), ("within-cat", within))}
    dt = time.perf_counter() - t0
    cats = list(results["own"].per_category)
    print(f"{'answers':<12}" + "".join(f"{c:>13}" for c in cats) + f"{'static':>9}{'dynamic':>9}")
    for name, res in results.items():
        avg = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
        print(f"{name:<12}" + "".join(f"{res.per_category[c]:13.1f}" for c in cats) + f"{avg(res.static):>9}{avg(res.dynamic):>9}")
    print(f"probe speed: {3 * len(recs) / dt:.0f} answers/s")


def run_cli(argv: list[str], pythonpath: str | None = None, cwd: Path | None = None) -> dict:
    """One ``geovla`` command in a fresh interpreter: wall s, CPU s (user + sys of the process and the workers
    it waited for, from wait4), peak RSS MB of the main process (VmHWM), whether torch got imported."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    if pythonpath:
        env["PYTHONPATH"] = pythonpath + os.pathsep + env.get("PYTHONPATH", "")
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t = time.perf_counter()
        # run outside the repository: ``python -c`` puts the working directory first on sys.path, which
        # would shadow a baseline given on PYTHONPATH with this tree's geovla_core
        proc = subprocess.Popen([sys.executable, "-c", RUN, *argv], env=env, stdout=out, stderr=err, text=True,
                                cwd=str(cwd or tempfile.gettempdir()))
        _, status, ru = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t
        proc.returncode = os.waitstatus_to_exitcode(status)
        err.seek(0)
        text = err.read()
    if proc.returncode != 0:
        raise SystemExit(f"geovla {' '.join(argv)} failed (exit {proc.returncode}):\n{text[-2000:]}")
    code = text.rsplit("CODE ", 1)[-1].split("\n", 1)[0]
    want = Path(pythonpath) if pythonpath else REPO
    if not Path(code).resolve().is_relative_to(want.resolve()):
        raise SystemExit(f"geovla_core came from {code}, expected it under {want}")
    hwm = text.rsplit("HWM", 1)[-1].split()
    return {"wall": wall, "cpu": ru.ru_utime + ru.ru_stime, "rss": int(hwm[0]) / 1024 if hwm else float("nan"),
            "torch": "TORCH True" in text}


def tree_digest(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


def export_rev(rev: str, dest: Path) -> Path:
    """``geovla_core`` as it was at ``rev`` (git archive), importable from ``dest`` ahead of the install."""
    data = subprocess.run(["git", "-C", str(REPO), "archive", rev, "geovla_core"], check=True, capture_output=True).stdout
    dest.mkdir(parents=True, exist_ok=True)
    subprocess.run(["tar", "-x", "-C", str(dest)], input=data, check=True)
    return dest


def tile_scenes(src: Path, dest: Path, k: int) -> int:
    """``src`` repeated ``k`` times under new tokens (records and images hard-linked), as one scene dataset."""
    manifest = json.loads((src / "manifest.json").read_text())
    (dest / "front").mkdir(parents=True)
    summaries = []
    with open(dest / "scenes.jsonl", "w") as fh:
        for rep in range(k):
            with open(src / "scenes.jsonl") as lines:  # streamed: the bench process stays small
                for line, summ in zip((ln for ln in lines if ln.strip()), manifest["records"]):
                    rec = json.loads(line)
                    token = f"{rec['token']}-x{rep}" if rep else rec["token"]
                    image = f"front/{token}{Path(rec['image']).suffix}"
                    os.link(src / rec["image"], dest / image)
                    fh.write(json.dumps({**rec, "token": token, "image": image}, separators=(",", ":")) + "\n")
                    summaries.append({**summ, "token": token})
    manifest = {**manifest, "num_scenes": len(summaries), "records": summaries}
    (dest / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return len(summaries)


def frames_build(args, scenes: Path, work: Path) -> None:
    """One navtrain-scale build: ``--frames`` frames (the scene dataset tiled under new tokens as often as
    needed, then cut with ``--limit-scenes``), n = 1.5 x frames, the CLI's default workers."""
    base = json.loads((scenes / "manifest.json").read_text())["num_scenes"]
    k = -(-args.frames // base)
    tiled = work / "frames"
    t = time.perf_counter()
    tile_scenes(scenes, tiled, k)
    print(f"\nnavtrain-scale build: {scenes.name} ({base} frames) tiled {k} times under new tokens in "
          f"{time.perf_counter() - t:.0f} s (not timed), --limit-scenes {args.frames}, default workers", flush=True)
    m = str(int(1.5 * args.frames))
    out = work / "qa-frames"
    res = run_cli(["qa", "build", "--scenes", str(tiled), "--out", str(out), "--n", m,
                   "--limit-scenes", str(args.frames)])
    lines = sum(1 for _ in open(out / "geo_qa.jsonl", encoding="utf-8"))
    shutil.rmtree(out)
    shutil.rmtree(tiled)
    print(f"{'frames':>8}{'n':>8}{'records':>9}{'wall s':>9}{'CPU s':>9}{'CPU ms/frame':>14}{'peak MB':>9}")
    print(f"{args.frames:8d}{m:>8}{lines:9d}{res['wall']:9.1f}{res['cpu']:9.1f}{1e3 * res['cpu'] / args.frames:14.3f}"
          f"{res['rss']:9.0f}")


def cli_bench(args) -> None:
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}, {os.cpu_count()} CPUs")
    work = Path(tempfile.mkdtemp(prefix="bench_qa_"))
    try:
        scenes = Path(args.scenes) if args.scenes else work / "scenes"
        if not args.scenes:
            print("building 2,000 scenes (geovla scenes build --n 2000 --workers 2; not timed) ...", flush=True)
            run_cli(["scenes", "build", "--n", "2000", "--workers", "2", "--out", str(scenes)])
        base = export_rev(args.baseline_rev, work / "baseline") if args.baseline_rev else None
        n = str(args.n_cli)
        help_ = min((run_cli(["qa", "build", "--help"]) for _ in range(3)), key=lambda r: r["wall"])
        print(f"\nstart-up: geovla qa build --help {help_['wall']:.2f} s wall, {help_['cpu']:.2f} s CPU "
              f"(best of 3), torch imported: {'yes' if help_['torch'] else 'no'}")
        print(f"\ngeovla qa build --scenes S --n {n} ({scenes}); best of {args.repeat}")
        print(f"{'implementation':<34}{'wall s':>8}{'CPU s':>8}{'peak MB':>9}{'wall x':>8}{'CPU x':>7}  torch  same bytes")
        rows = []
        if base is not None:
            rows.append((f"baseline {args.baseline_rev}", [], str(base)))
        for w in (1, 2):
            rows.append((f"this tree, --workers {w}", ["--workers", str(w)], None))
        rows.append(("this tree, default (auto workers)", [], None))
        ref_digest, ref = None, None
        for label, extra, pypath in rows:
            best = None
            for r in range(args.repeat):
                out = work / f"qa-{len(label)}-{r}"
                res = run_cli(["qa", "build", "--scenes", str(scenes), "--out", str(out), "--n", n, *extra], pypath)
                res["digest"] = tree_digest(out)
                shutil.rmtree(out)
                best = res if best is None or res["wall"] < best["wall"] else best
            ref = ref or best
            ref_digest = ref_digest or best["digest"]
            print(f"{label:<34}{best['wall']:8.2f}{best['cpu']:8.2f}{best['rss']:9.0f}{best['wall'] / ref['wall']:8.2f}"
                  f"{best['cpu'] / ref['cpu']:7.2f}  {'yes' if best['torch'] else 'no':<5}  "
                  f"{'yes' if best['digest'] == ref_digest else 'NO'}")
        scales = [int(x) for x in args.scale.split(",") if x.strip()]
        if scales:
            print(f"\nscaled builds: the {scenes.name} dataset tiled k times under new tokens, n = 1.5 x frames, "
                  f"--workers {args.workers}")
            print(f"{'implementation':<22}{'frames':>8}{'n':>8}{'wall s':>8}{'CPU s':>8}{'CPU ms/frame':>14}{'peak MB':>9}")
            results = []
            for k in scales:
                tiled = work / f"tiled{k}"
                frames = tile_scenes(scenes, tiled, k)
                impls = [("this tree", ["--workers", str(args.workers)], None)]
                if base is not None and k in (scales[0], scales[-1]):
                    impls.insert(0, (f"baseline {args.baseline_rev}", [], str(base)))
                for label, extra, pypath in impls:
                    out = work / f"qa-tiled{k}"
                    m = str(int(1.5 * frames))
                    res = run_cli(["qa", "build", "--scenes", str(tiled), "--out", str(out), "--n", m, *extra], pypath)
                    shutil.rmtree(out)
                    print(f"{label:<22}{frames:8d}{m:>8}{res['wall']:8.2f}{res['cpu']:8.2f}"
                          f"{1e3 * res['cpu'] / frames:14.3f}{res['rss']:9.0f}", flush=True)
                    if pypath is None:
                        results.append((frames, res))
                shutil.rmtree(tiled)
            if len(results) >= 2:
                (f0, r0), (f1, r1) = results[0], results[-1]
                per0, per1 = r0["cpu"] / f0, r1["cpu"] / f1
                slope_cpu = (r1["cpu"] - r0["cpu"]) / (f1 - f0)
                slope_wall = (r1["wall"] - r0["wall"]) / (f1 - f0)
                slope_mb = (r1["rss"] - r0["rss"]) / (f1 - f0)
                print(f"linearity: CPU per frame at {f1} frames / at {f0} frames = {per1 / per0:.2f} "
                      f"(1.00 = linear; quadratic would be {f1 / f0:.1f})")
                print(f"extrapolated to 100,000 frames (n = 150,000) from the {f0}->{f1} slope: "
                      f"CPU {r1['cpu'] + slope_cpu * (100_000 - f1):.0f} s, wall on this machine "
                      f"{r1['wall'] + slope_wall * (100_000 - f1):.0f} s "
                      f"({(r1['wall'] + slope_wall * (100_000 - f1)) / 60:.1f} min), peak memory "
                      f"{r1['rss'] + slope_mb * (100_000 - f1):.0f} MB ({1e3 * slope_mb:.1f} kB per frame)")
        if args.frames:
            frames_build(args, scenes, work)
        print(f"\nload average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--scenes-per-map", type=int, default=60)
    ap.add_argument("--scenes", default=None, help="planning-scene dataset directory instead of sampled poses")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--probe", default=None, help="a Geo-QA directory: report own-vs-shuffled probe scores instead")
    ap.add_argument("--cli", action="store_true", help="time geovla qa build from the CLI (see above)")
    ap.add_argument("--n-cli", type=int, default=3000, help="samples of the --cli build (3000)")
    ap.add_argument("--baseline-rev", default="2cee510",
                    help="git revision of the baseline implementation for --cli ('' to skip)")
    ap.add_argument("--repeat", type=int, default=1, help="--cli: best of this many runs per row")
    ap.add_argument("--scale", default="1,2,5", help="--cli: tiling factors of the scaled builds ('' to skip)")
    ap.add_argument("--workers", type=int, default=2, help="--cli: workers of the scaled builds")
    ap.add_argument("--frames", type=int, default=0,
                    help="--cli: also one build over this many frames (e.g. 100000, navtrain's size): the scene "
                         "dataset tiled under new tokens, n = 1.5 x frames, default workers (0: skip)")
    args = ap.parse_args()
    if args.probe:
        probe_check(args.probe, args.seed)
        return
    if args.cli:
        cli_bench(args)
        return
    from geovla_core.plugins import get_registry
    from geovla_core.qa.build import build_dataset, select_generators
    from geovla_core.qa.sampling import balanced_samples

    get_registry("qa_generator")  # plugin discovery is not part of the measurement
    if args.scenes:
        from geovla_core.qa.sources import scenes_from_dataset

        make = lambda: scenes_from_dataset(args.scenes)  # noqa: E731
    else:
        make = lambda: pose_scenes(args.scenes_per_map, args.seed)  # noqa: E731
    make()  # warm the map cache: loading maps is the map benchmark's business
    for kind in ("static", "dynamic"):
        scenes = make()  # fresh scenes: no memoised answers
        t0 = time.perf_counter()
        samples = balanced_samples(scenes, select_generators(kind), args.n, args.seed)
        t_qa = time.perf_counter() - t0
        scenes = make()
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            res = build_dataset(scenes, tmp, args.n, kind=kind, seed=args.seed)
            t_build = time.perf_counter() - t0
        print(f"{kind:8s} scenes={len(scenes):5d} n={len(samples):5d}  qa: {len(samples) / t_qa:8.1f} samples/s "
              f"({1e3 * t_qa / len(samples):.2f} ms/sample)   build with {res.images} images: "
              f"{len(res.records) / t_build:8.1f} samples/s")


if __name__ == "__main__":
    main()
