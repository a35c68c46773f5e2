"""Geo-QA generation throughput: samples per second for the static and the dynamic kind.

The paper's GPT-5.4 route takes seconds per sample; the built-in generators answer from the map
queries. By default the scenes are ego poses sampled on the drivable lanes of the bundled maps (other
sampled poses stand in as agents, so the dynamic kind has traffic); with ``--scenes DIR`` a planning-
scene dataset is used instead. Reported: sampling + answering (``qa``) and the full build with the
JPEG images written (``build``).

    python benchmarks/bench_qa.py [--n 1000] [--scenes-per-map 60] [--scenes DIR]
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--scenes-per-map", type=int, default=60)
    ap.add_argument("--scenes", default=None, help="planning-scene dataset directory instead of sampled poses")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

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
