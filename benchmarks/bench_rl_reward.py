"""Reward throughput of the RL stage: PDMS of sampled plans through PDMSReward (the scorer's batch path).

On generated scenes of the bundled maps, G noisy copies of each scene's expert plan are scored (i) through
PDMSReward in one call per step (B scenes x G plans; the scorer's memo keeps each scene's reference) and
(ii) one plan per PDMScorer.score call (the baseline), interleaved in one process. Prints plans/s of each,
the first (cold: references planned) and the warm steps apart, and the ratio.

    python benchmarks/bench_rl_reward.py [--scenes 16] [--group 8] [--steps 5]
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=16)
    ap.add_argument("--group", type=int, default=8)
    ap.add_argument("--steps", type=int, default=5)
    args = ap.parse_args()
    from geovla_core.scenes.build import BuildConfig, build_dataset, bundled_map_files
    from geovla_core.scenes.camera import CameraConfig
    from geovla_core.scenes.dataset import SceneDataset
    from geovla_core.scoring import PDMScorer
    from geovla_core.scoring.from_scene import scoring_scene
    from geovla_core.scoring.reward import PDMSReward

    out = tempfile.mkdtemp()
    maps = [p for p in bundled_map_files() if "simple_4way" in p.name]
    build_dataset(BuildConfig(maps=maps, n=args.scenes, seed=0, include_logged=False,
                              camera=CameraConfig(height=16, width=32)), out, overwrite=True)
    ds = SceneDataset(out, load_images=False)
    scenes = [scoring_scene(ds.scene(i)) for i in range(len(ds))]
    rng = np.random.default_rng(0)
    tokens = [s.token for s in scenes for _ in range(args.group)]
    expert = np.stack([s.expert_trajectory for s in scenes for _ in range(args.group)])

    def plans():
        return expert + rng.normal(0, 0.5, expert.shape) * [1, 1, 0.05]

    reward = PDMSReward(scenes)
    t = time.perf_counter()
    reward(tokens, plans())
    cold = len(tokens) / (time.perf_counter() - t)
    single = PDMScorer()
    for s in scenes:  # warm the baseline's memo too, so both compare warm steps
        single.score([s], {s.token: s.expert_trajectory})
    batch_t, one_t = 0.0, 0.0
    for _ in range(args.steps):
        p = plans()
        t = time.perf_counter()
        reward(tokens, p)
        batch_t += time.perf_counter() - t
        t = time.perf_counter()
        for tok, plan in zip(tokens, p):
            single.score([next(s for s in scenes if s.token == tok)], {tok: plan})
        one_t += time.perf_counter() - t
    n = args.steps * len(tokens)
    print(f"{args.scenes} scenes x {args.group} plans per step, {args.steps} warm steps")
    print(f"PDMSReward, first step (references planned): {cold:8.1f} plans/s")
    print(f"PDMSReward, warm steps:                      {n / batch_t:8.1f} plans/s")
    print(f"one plan per PDMScorer.score call (warm):    {n / one_t:8.1f} plans/s")
    print(f"ratio batch / one-by-one: {one_t / batch_t:.2f}")


if __name__ == "__main__":
    main()
