"""``geovla pretrain CONFIG.yaml [key=value ...] [--output DIR] [--resume]``: stage 1 on a Geo-QA directory.

Runs unchanged under ``torchrun --nproc_per_node N -m geovla_core.cli.main pretrain ...`` (DDP).
"""

from __future__ import annotations

import argparse
import json


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("pretrain", help="stage 1: geometry-aware pretraining of a backbone on Geo-QA")
    p.add_argument("config", help="a YAML config, or a bundled one by name (pretrain, pretrain_tiny)")
    p.add_argument("overrides", nargs="*", help="OmegaConf dotlist overrides, e.g. optim.lr=1e-4 data.path=geoqa/")
    p.add_argument("--output", "-o", default="runs/stage1", help="output directory (default: runs/stage1)")
    p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..errors import ConfigError
    from ..plugins import get_registry
    from ..qa.dataset import GeoQADataset
    from ..recipe.config import load_config
    from ..recipe.stage1 import pretrain

    cfg = load_config(args.config, args.overrides)
    if not cfg.data.path:
        raise ConfigError("data.path is not set: give the Geo-QA directory, e.g. data.path=runs/geoqa")
    dataset = GeoQADataset(cfg.data.path, categories=cfg.data.categories)
    backbone = get_registry("backbone").get(cfg.backbone.name)(dict(cfg.backbone.config))
    result = pretrain(backbone, dataset, cfg, args.output, resume=args.resume)
    print(json.dumps({"steps": result.steps, "eval_before": result.eval_before, "eval_after": result.eval_after,
                      "adapter_dir": str(result.adapter_dir) if result.adapter_dir else None,
                      "merged_dir": str(result.merged_dir) if result.merged_dir else None}, indent=2))
    return 0
