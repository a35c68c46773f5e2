"""What the RL stage adds: each planner after stage 2, then after RL with PDMS rewards, on both held-out sets.

The quickstart's data and stage-2 settings (geovla_core/configs/quickstart.yaml, scaled down by the overrides
below): scenes on the bundled maps (two maps held out), a second held-out set of new scenes on the training
maps, the tiny random LLaVA-style backbone (no stage 1: the baseline backbone), stage 2 as in the quickstart.
Then ``geovla_core.recipe.rl.reinforce`` on the training scenes with rewards from geovla's PDM scorer
(DiffGRPO for ReCogDrive, GRPO for DynVLA) and both held-out sets scored again. Prints and writes
``results.json``: PDMS after stage 2, after RL, and the per-scene paired difference with its 95 % bootstrap
interval (scenes a planner could not be scored on in either run are counted, not dropped silently).

    nice -n 10 python examples/rl_effect.py --out runs/rl_effect [--scenes 500] [--eval 150] [--rl-steps 60]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/rl_effect")
    ap.add_argument("--scenes", type=int, default=500)
    ap.add_argument("--eval", type=int, default=150, help="scenes per held-out set")
    ap.add_argument("--epochs", type=int, default=30, help="stage-2 epochs (the quickstart's 30)")
    ap.add_argument("--rl-steps", type=int, default=60)
    ap.add_argument("--rl-scenes", type=int, default=8, help="scenes per RL step")
    ap.add_argument("--rl-lr", type=float, default=1e-3)
    ap.add_argument("--planners", default="recogdrive,dynvla")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    import torch

    from geovla_core.plugins import get_registry
    from geovla_core.quickstart.evaluation import Evaluator, pick_eval_indices
    from geovla_core.quickstart.pipeline import (
        _to_dict, build_same_map_scenes, build_scenes, load_backbone, load_quickstart_config, make_backbone,
        tokenizer_corpus)
    from geovla_core.quickstart.report import paired_difference
    from geovla_core.recipe.rl import reinforce
    from geovla_core.recipe.stage2 import finetune
    from geovla_core.scenes.dataset import SceneDataset
    from geovla_core.scoring.from_scene import scoring_scene
    from geovla_core.scoring.reward import PDMSReward
    from geovla_core.seeding import derive_seed, isolated_rng

    torch.set_num_threads(1)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").unlink(missing_ok=True)
    cfg = load_quickstart_config(overrides=[f"output_dir={out}", f"seed={args.seed}", f"scenes.n={args.scenes}",
                                            f"eval.same_map_scenes={args.eval}", f"eval.max_scenes={args.eval}",
                                            f"finetune.epochs={args.epochs}"])
    t0 = time.perf_counter()
    build_scenes(cfg, out / "scenes")
    build_same_map_scenes(cfg, out / "scenes_same_maps")
    train = SceneDataset(out / "scenes", split="train")
    sets = {"held-out maps": SceneDataset(out / "scenes", split="holdout"),
            "training maps, new scenes": SceneDataset(out / "scenes_same_maps", split="train")}
    corpus = tokenizer_corpus(out / "scenes", int(cfg.backbone.get("tokenizer_corpus", 500)), args.seed)
    base_dir = make_backbone(cfg, corpus, out / "backbone")
    evaluators = {k: Evaluator(ds, pick_eval_indices(len(ds), args.eval, args.seed), out / f"eval_{i}")
                  for i, (k, ds) in enumerate(sets.items())}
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
                     "eval_scenes": {k: len(e.indices) for k, e in evaluators.items()}, "planners": {}}
    presets = {"recogdrive": "diffgrpo", "dynvla": "grpo"}
    for name in args.planners.split(","):
        seed = derive_seed(args.seed, "stage2", name)
        with isolated_rng(seed):
            planner = get_registry("planner").get(name)({**_to_dict(cfg.planners)[name],
                                                        "backbone": load_backbone(cfg, base_dir)})
        fine = {**_to_dict(cfg.finetune), "seed": seed, "progress": False}
        fine.setdefault("cache", {})["dir"] = str(out / "feature_cache")
        finetune(planner, train, fine, out / "stage2" / name)
        before = {}
        for k, ev in evaluators.items():
            with isolated_rng(derive_seed(seed, "eval")):
                before[k] = ev.evaluate_planner(f"{name} stage 2", planner)[0]
        rl_cfg = {"preset": presets[name], "steps": args.rl_steps, "scenes_per_step": args.rl_scenes, "device": "cpu",
                  "progress": False, "seed": derive_seed(args.seed, "rl", name), "optim": {"lr": args.rl_lr},
                  "save_planner": False}
        t_rl = time.perf_counter()
        res = reinforce(planner, train, reward_fn, rl_cfg, out / "rl" / name)
        rl_s = time.perf_counter() - t_rl
        entry = {"rl": {**rl_cfg, "seconds": rl_s, "reward_samples_per_s": res.reward_samples_per_s,
                        "reward_first5": sum(r["reward_mean"] for r in res.history[:5]) / 5,
                        "reward_last5": sum(r["reward_mean"] for r in res.history[-5:]) / 5}, "sets": {}}
        for k, ev in evaluators.items():
            with isolated_rng(derive_seed(seed, "eval")):
                after = ev.evaluate_planner(f"{name} RL", planner)[0]
            d, lo, hi = paired_difference(after, before[k])
            invalid = sum(1 for row in (before[k], after) for v in row.scene_scores.values() if v != v)
            entry["sets"][k] = {"pdms_stage2": before[k].summary["score"], "pdms_rl": after.summary["score"],
                                "rl_minus_stage2": {"mean": d, "ci95": [lo, hi]}, "invalid_scene_scores": invalid}
            print(f"{name:10s} {k:26s} stage 2 {100 * before[k].summary['score']:5.1f}  RL {100 * after.summary['score']:5.1f}"
                  f"  diff {100 * d:+5.1f} [{100 * lo:+5.1f}, {100 * hi:+5.1f}]", flush=True)
        results["planners"][name] = entry
    results["seconds"] = time.perf_counter() - t0
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
