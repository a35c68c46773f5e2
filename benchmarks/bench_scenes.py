"""Scene-building throughput: generated scenes/s (simulation only, and with rendering), render time,
and an end-to-end ``geovla scenes build`` on the bundled maps.

    python benchmarks/bench_scenes.py [--n 2000] [--workers 2] [--out DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2000, help="scenes in the end-to-end build")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    from geovla_core.scenes.build import BuildConfig, build_dataset, bundled_map_files, render_scene
    from geovla_core.scenes.camera import Camera
    from geovla_core.scenes.generated import generate_scene
    from geovla_core.scenes.scene import MapRef, load_map_cached

    maps = bundled_map_files()
    rmaps = [load_map_cached(str(p)) for p in maps]
    cam = Camera()
    t_gen = t_ren = 0.0
    n = 0
    for p, m in zip(maps, rmaps):
        ref = MapRef.for_file(p, m.name)
        for j in range(10):
            t0 = time.perf_counter()
            sc = generate_scene(m, ref, "b", np.random.default_rng(j))
            t1 = time.perf_counter()
            t_gen += t1 - t0
            if sc is not None:
                render_scene(sc, m, cam)
                t_ren += time.perf_counter() - t1
                n += 1
    print(f"generate (simulate + label): {len(maps) * 10 / t_gen:.1f} draws/s on one core")
    print(f"render 64x128 (2x2 supersampled): {1000 * t_ren / max(n, 1):.1f} ms/image")
    out = args.out or tempfile.mkdtemp(prefix="geovla-bench-")
    t0 = time.perf_counter()
    manifest = build_dataset(BuildConfig(maps=maps, n=args.n, seed=0, workers=args.workers), out, overwrite=True)
    dt = time.perf_counter() - t0
    c = manifest["counts"]
    print(f"build: {manifest['num_scenes']} scenes in {dt:.1f} s = {manifest['num_scenes'] / dt:.1f} scenes/s "
          f"({args.workers} workers) -> {out}")
    print(f"  command: {c['command']}\n  kind: {c['kind']}\n  scenario: {c['scenario']}\n  turning: {manifest['turning']}")


if __name__ == "__main__":
    main()
