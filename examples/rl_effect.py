"""What the RL stage adds: each planner after stage 2, then after RL with PDMS rewards, on both held-out sets.

The quickstart's data and stage-2 settings (``effect_setup.py``: scenes on the bundled maps with two maps held
out, new scenes on the training maps, the tiny random backbone, stage 2 as in the quickstart). Then
``geovla_core.recipe.rl.reinforce`` on the training scenes with rewards from geovla's PDM scorer (DiffGRPO for
ReCogDrive, GRPO for DynVLA) and both held-out sets scored again. Prints and writes
``results.json``: PDMS after stage 2, after RL, and the per-scene paired difference with its 95 % bootstrap
interval (scenes a planner could not be scored on in either run are counted, not dropped silently).

    nice -n 10 python examples/rl_effect.py --out runs/rl_effect [--scenes 500] [--eval 150] [--rl-steps 60]
"""

from __future__ import annotations

import argparse
import time

from effect_setup import add_data_args, build_data, run_example


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_data_args(ap, "runs/rl_effect")
    ap.add_argument("--rl-steps", type=int, default=60)
    ap.add_argument("--rl-scenes", type=int, default=8, help="scenes per RL step")
    ap.add_argument("--rl-lr", type=float, default=1e-3)
    ap.add_argument("--planners", default="recogdrive,dynvla")
    args = ap.parse_args()

    from geovla_core.quickstart.report import paired_difference
    from geovla_core.recipe.rl import reinforce
    from geovla_core.scoring.from_scene import scoring_scene
    from geovla_core.scoring.reward import PDMSReward
    from geovla_core.seeding import derive_seed

    t0 = time.perf_counter()
    data = build_data(args)
    train = data.train
    reward = PDMSReward([])
    tokens: dict[int, str] = {}

    def reward_fn(indices, poses):
        for i in set(indices):
            if i not in tokens:
                scene = train.scene(i, load_image=False)
                tokens[i] = scene.token
                reward.scenes[scene.token] = scoring_scene(scene)
        return reward([tokens[i] for i in indices], poses)

    results: dict = {"args": vars(args), "train_scenes": len(train),
                     "eval_scenes": {k: len(e.indices) for k, e in data.evaluators.items()}, "planners": {}}
    presets = {"recogdrive": "diffgrpo", "dynvla": "grpo"}
    for name in args.planners.split(","):
        seed = derive_seed(args.seed, "stage2", name)
        planner = data.stage2(name, seed)
        before = data.evaluate(f"{name} stage 2", planner, seed)
        rl_cfg = {"preset": presets[name], "steps": args.rl_steps, "scenes_per_step": args.rl_scenes, "device": "cpu",
                  "progress": False, "seed": derive_seed(args.seed, "rl", name), "optim": {"lr": args.rl_lr},
                  "save_planner": False}
        t_rl = time.perf_counter()
        res = reinforce(planner, train, reward_fn, rl_cfg, data.out / "rl" / name)
        rl_s = time.perf_counter() - t_rl
        entry = {"rl": {**rl_cfg, "seconds": rl_s, "reward_samples_per_s": res.reward_samples_per_s,
                        "reward_first5": sum(r["reward_mean"] for r in res.history[:5]) / 5,
                        "reward_last5": sum(r["reward_mean"] for r in res.history[-5:]) / 5}, "sets": {}}
        after_all = data.evaluate(f"{name} RL", planner, seed)
        for k, after in after_all.items():
            d, lo, hi = paired_difference(after, before[k])
            invalid = sum(1 for row in (before[k], after) for v in row.scene_scores.values() if v != v)
            entry["sets"][k] = {"pdms_stage2": before[k].summary["score"], "pdms_rl": after.summary["score"],
                                "rl_minus_stage2": {"mean": d, "ci95": [lo, hi]}, "invalid_scene_scores": invalid}
            print(f"{name:10s} {k:26s} stage 2 {100 * before[k].summary['score']:5.1f}  RL {100 * after.summary['score']:5.1f}"
                  f"  diff {100 * d:+5.1f} [{100 * lo:+5.1f}, {100 * hi:+5.1f}]", flush=True)
        results["planners"][name] = entry
    results["seconds"] = time.perf_counter() - t0
    data.write_results(results)


if __name__ == "__main__":
    run_example(main)
