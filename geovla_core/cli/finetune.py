"""``geovla finetune CONFIG.yaml [key=value ...]``: stage 2 of a registered planner on a scene dataset
(``geo=true``: stage 1 on Geo-QA first, i.e. :func:`geovla_core.apply`). The trained planner is saved
with ``save_pretrained`` and can be used with ``geovla plan --planner DIR``."""

from __future__ import annotations

import argparse
import json


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("finetune", help="stage 2 (and with geo=true stage 1 first) of a planner on scenes")
    p.add_argument("config", help="YAML config (see geovla_core/configs/finetune.yaml)")
    p.add_argument("overrides", nargs="*", help="OmegaConf dotlist overrides, e.g. data.scenes=runs/scenes geo=true")
    p.add_argument("--resume", action="store_true",
                   help="continue stage 2 from the newest checkpoint in output_dir/checkpoints "
                        "(written every finetune.checkpoint_every steps)")
    p.set_defaults(func=run)


def load(path: str, overrides: list[str]) -> dict:
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    from ..errors import ConfigError

    bad = [o for o in overrides if "=" not in o]
    if bad:
        raise ConfigError(f"override {bad[0]!r} must look like key=value (e.g. finetune.optim.lr=1e-4)")
    try:
        from ..yamlload import load_yaml

        node = OmegaConf.merge(load_yaml(path), OmegaConf.from_dotlist(overrides))
        return OmegaConf.to_container(node, resolve=True)
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    except OmegaConfBaseException as exc:
        raise ConfigError(f"{path}: {getattr(exc, 'msg', exc)}") from None


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..errors import ConfigError
    from ..plugins import get_registry

    cfg = load(args.config, list(args.overrides))
    data = cfg.get("data") or {}
    planner_cfg = cfg.get("planner") or {}
    if not planner_cfg.get("name"):
        raise ConfigError(f"{args.config}: planner.name is not set (a registered planner, see geovla plugins)")
    if not data.get("scenes"):
        raise ConfigError(f"{args.config}: data.scenes is not set: give a scene dataset, e.g. data.scenes=runs/scenes")
    from ..scenes.dataset import SceneDataset

    from ..seeding import derive_seed, isolated_rng

    scenes = SceneDataset(data["scenes"], split=data.get("split"))
    seed = int((cfg.get("finetune") or {}).get("seed", 0))
    with isolated_rng(derive_seed(seed, "planner", planner_cfg["name"])):  # decoder init: seeded, isolated
        planner = get_registry("planner").get(planner_cfg["name"])(dict(planner_cfg.get("config") or {}))
    out = Path(cfg.get("output_dir") or "runs/finetune")
    if cfg.get("geo"):
        if args.resume:
            raise ConfigError("--resume continues stage 2 alone; with geo=true run `geovla pretrain --resume` "
                              "and then finetune the saved Phi*")
        if not data.get("qa"):
            raise ConfigError(f"{args.config}: geo=true needs data.qa (a Geo-QA directory)")
        from ..qa.dataset import GeoQADataset
        from ..recipe.apply import run_apply

        section = {"pretrain": cfg.get("pretrain") or {}, "finetune": cfg.get("finetune") or {}}
        res = run_apply(planner, section, qa_dataset=GeoQADataset(data["qa"]), plan_dataset=scenes, output_dir=out)
        stage2 = res.stage2
        extra = {"stage1_steps": res.stage1.steps, "stage1_eval_after": res.stage1.eval_after}
    else:
        from ..recipe.stage2 import finetune

        stage2 = finetune(planner, scenes, cfg.get("finetune") or {}, out, resume=args.resume)
        extra = {}
    print(json.dumps({"planner": planner_cfg["name"], "geo": bool(cfg.get("geo")), "scenes": len(scenes),
                      "steps": stage2.steps, "final_loss": stage2.history[-1]["loss"] if stage2.history else None,
                      "samples_per_s": round(stage2.samples_per_s, 2), "cache_bytes": stage2.cache_bytes,
                      "planner_dir": str(stage2.planner_dir) if stage2.planner_dir else None, **extra}, indent=2))
    return 0
