"""``geovla rl CONFIG.yaml [key=value ...]``: the RL stage of a stage-2 planner on a scene dataset, with the
PDM score of each sampled plan (geovla's scorer, batch path) as its reward. Runs under ``torchrun`` as is."""

from __future__ import annotations

import argparse
import json


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("rl", help="RL (GRPO / DiffGRPO) of a planner's decoder with PDMS rewards")
    p.add_argument("config", help="a YAML config, or a bundled one by name (rl_tiny)")
    p.add_argument("overrides", nargs="*", help="OmegaConf dotlist overrides, e.g. rl.steps=50 rl.preset=grpo")
    p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in output_dir/checkpoints")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..errors import ConfigError
    from ..plugins import get_registry
    from ..recipe.jobs import load_rl_job

    job = load_rl_job(args.config, list(args.overrides))
    data, planner_cfg = job.data, job.planner
    if not planner_cfg.name:
        raise ConfigError(f"{args.config}: planner.name is not set (a registered planner, see geovla plugins)")
    if not data.scenes:
        raise ConfigError(f"{args.config}: data.scenes is not set: give a scene dataset, e.g. data.scenes=runs/scenes")
    build = dict(planner_cfg.config)
    if planner_cfg.pretrained:
        build = {"pretrained": planner_cfg.pretrained, **{k: v for k, v in build.items() if k == "backbone"}}
    from ..recipe.rl import reinforce
    from ..scenes.dataset import SceneDataset
    from ..scoring import PDMScorer
    from ..scoring.from_scene import scoring_scene
    from ..scoring.reward import PDMSReward

    scenes = SceneDataset(data.scenes, split=data.split)
    planner = get_registry("planner").get(planner_cfg.name)(build)
    reward = PDMSReward([], PDMScorer(workers=job.scoring.workers))
    tokens: dict[int, str] = {}

    def reward_fn(indices, poses):
        for i in set(indices):
            if i not in tokens:
                scene = scenes.scene(i, load_image=False)
                tokens[i] = scene.token
                reward.scenes[scene.token] = scoring_scene(scene)
        return reward([tokens[i] for i in indices], poses)

    out = Path(job.output_dir)
    res = reinforce(planner, scenes, reward_fn, job.rl, out, resume=args.resume)
    print(json.dumps({"planner": planner_cfg.name, "scenes": len(scenes), "steps": res.steps,
                      "reward_first": res.history[0]["reward_mean"] if res.history else None,
                      "reward_last": res.history[-1]["reward_mean"] if res.history else None,
                      "reward_samples_per_s": round(res.reward_samples_per_s, 2),
                      "planner_dir": str(res.planner_dir) if res.planner_dir else None}, indent=2))
    return 0
