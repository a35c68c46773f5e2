"""Geo-QA generation throughput: samples per second for the static and the dynamic kind.

The paper's GPT-5.4 route takes seconds per sample; the built-in generators answer from the map
queries. By default the scenes are ego poses sampled on the drivable lanes of the bundled maps (other
sampled poses stand in as agents, so the dynamic kind has traffic); with ``--scenes DIR`` a planning-
scene dataset is used instead. Reported: sampling + answering (``qa``) and the full build with the
JPEG images written (``build``).

    python benchmarks/bench_qa.py [--n 1000] [--scenes-per-map 60] [--scenes DIR]
    python benchmarks/bench_qa.py --probe QA_DIR   # probe sanity: own answers vs shuffled answers
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings

import numpy as np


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--scenes-per-map", type=int, default=60)
    ap.add_argument("--scenes", default=None, help="planning-scene dataset directory instead of sampled poses")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--probe", default=None, help="a Geo-QA directory: report own-vs-shuffled probe scores instead")
    args = ap.parse_args()
    if args.probe:
        probe_check(args.probe, args.seed)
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
