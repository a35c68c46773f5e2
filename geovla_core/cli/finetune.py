"""``geovla finetune CONFIG.yaml [key=value ...]``: stage 2 of a registered planner on a scene dataset
(``geo=true``: stage 1 on Geo-QA first, i.e. :func:`geovla_core.apply`). The trained planner is saved
with ``save_pretrained`` and can be used with ``geovla plan --planner DIR``."""

from __future__ import annotations

import argparse
import json


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("finetune", help="stage 2 (and with geo=true stage 1 first) of a planner on scenes")
    p.add_argument("config", help="a YAML config, or a bundled one by name (finetune, finetune_tiny)")
    p.add_argument("overrides", nargs="*", help="OmegaConf dotlist overrides, e.g. data.scenes=runs/scenes geo=true")
    p.add_argument("--resume", action="store_true",
                   help="continue stage 2 from the newest checkpoint in output_dir/checkpoints "
                        "(written every finetune.checkpoint_every steps)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..errors import ConfigError
    from ..plugins import get_registry
    from ..recipe.jobs import load_job

    job = load_job(args.config, list(args.overrides))  # parsed once; each stage gets its typed section
    data, name = job.data, job.planner.name
    if not name:
        raise ConfigError(f"{args.config}: planner.name is not set (a registered planner, see geovla plugins)")
    if not data.scenes:
        raise ConfigError(f"{args.config}: data.scenes is not set: give a scene dataset, e.g. data.scenes=runs/scenes")
    from ..scenes.dataset import SceneDataset

    from ..seeding import derive_seed, isolated_rng

    scenes = SceneDataset(data.scenes, split=data.split)
    with isolated_rng(derive_seed(job.finetune.seed, "planner", name)):  # decoder init: seeded, isolated
        planner = get_registry("planner").get(name)(dict(job.planner.config))
    out = Path(job.output_dir)
    if job.geo:
        if args.resume:
            raise ConfigError("--resume continues stage 2 alone; with geo=true run `geovla pretrain --resume` "
                              "and then finetune the saved Phi*")
        if not data.qa:
            raise ConfigError(f"{args.config}: geo=true needs data.qa (a Geo-QA directory)")
        from ..qa.dataset import GeoQADataset
        from ..recipe.apply import run_apply

        res = run_apply(planner, job, qa_dataset=GeoQADataset(data.qa), plan_dataset=scenes, output_dir=out)
        stage2 = res.stage2
        extra = {"stage1_steps": res.stage1.steps, "stage1_eval_after": res.stage1.eval_after}
    else:
        from ..recipe.stage2 import finetune

        stage2 = finetune(planner, scenes, job.finetune, out, resume=args.resume)
        extra = {}
    print(json.dumps({"planner": name, "geo": job.geo, "scenes": len(scenes),
                      "steps": stage2.steps, "final_loss": stage2.history[-1]["loss"] if stage2.history else None,
                      "samples_per_s": round(stage2.samples_per_s, 2), "cache_bytes": stage2.cache_bytes,
                      "planner_dir": str(stage2.planner_dir) if stage2.planner_dir else None, **extra}, indent=2))
    return 0
