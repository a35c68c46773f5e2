"""``geovla_core.apply``: turn any planner that satisfies the planner contract into its Geo-VLA version.

    geo_planner = geovla_core.apply(planner, "configs/finetune.yaml", qa_dataset=qa, plan_dataset=scenes)

1. :func:`geovla_core.planner.check_planner` (duck-typed: nothing has to be inherited);
2. stage 1 (:func:`geovla_core.recipe.stage1.pretrain`) adapts ``planner.backbone`` on Geo-QA with
   LoRA + projection heads, the decoder passed as ``frozen``; the merged Phi* (heads discarded)
   replaces ``planner.backbone``;
3. stage 2 (:func:`geovla_core.recipe.stage2.finetune`) trains only ``planner.decoder`` with its own
   loss, Phi* frozen.

The planner is changed in place and returned; ``plan(PlanningInput) -> Trajectory`` is untouched.
Config keys: ``output_dir``, ``pretrain`` (a stage-1 config) and ``finetune`` (a stage-2 config).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import ConfigError, ValidationError
from ..planner import check_planner


@dataclass
class ApplyResult:
    planner: Any
    stage1: Any  # geovla_core.recipe.stage1.Stage1Result
    stage2: Any  # geovla_core.recipe.stage2.Stage2Result


def split_config(config: Any, overrides: Sequence[str] = ()) -> tuple[dict, dict, str | None]:
    """(pretrain section, finetune section, output_dir) from a YAML path, dict or OmegaConf node."""
    from omegaconf import DictConfig, OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    try:
        if config is None:
            node = OmegaConf.create({})
        elif isinstance(config, (str, Path)):
            if not Path(config).is_file():
                raise ConfigError(f"{config}: config file not found")
            node = OmegaConf.load(config)
        elif isinstance(config, (dict, DictConfig)):
            node = OmegaConf.create(config) if isinstance(config, dict) else config
        else:
            raise ConfigError(f"an apply config must be a path or a dict, got {type(config).__name__}")
        node = OmegaConf.merge(node, OmegaConf.from_dotlist(list(overrides)))
        data = OmegaConf.to_container(node, resolve=True)
    except OmegaConfBaseException as exc:
        raise ConfigError(f"{config}: {getattr(exc, 'msg', exc)}") from None
    unknown = sorted(set(data) - {"pretrain", "finetune", "output_dir", "planner", "data"})
    if unknown:
        raise ConfigError(f"apply config: unknown top-level key(s) {', '.join(unknown)}; "
                          f"expected pretrain, finetune, output_dir (planner, data are read by the CLI)")
    return dict(data.get("pretrain") or {}), dict(data.get("finetune") or {}), data.get("output_dir")


def run_apply(planner: Any, config: Any = None, *, qa_dataset: Sequence[dict], plan_dataset: Sequence[Any],
              output_dir: str | Path | None = None, overrides: Sequence[str] = ()) -> ApplyResult:
    """:func:`apply`, returning both stages' results as well."""
    from .stage1 import pretrain
    from .stage2 import finetune

    check_planner(planner)
    pre_cfg, fine_cfg, cfg_out = split_config(config, overrides)
    out = Path(output_dir or cfg_out or "runs/geovla")
    if qa_dataset is None or len(qa_dataset) == 0:
        raise ValidationError("apply() needs a non-empty qa_dataset (Geo-QA samples) for stage 1")
    stage1 = pretrain(planner.backbone, qa_dataset, pre_cfg, out / "stage1", frozen=[planner.decoder])
    try:
        planner.backbone = stage1.backbone  # Phi*: LoRA merged, projection heads discarded
    except AttributeError as exc:
        raise ValidationError(f"{type(planner).__name__}.backbone cannot be replaced by Phi* ({exc}); "
                              f"make it a plain attribute") from None
    stage2 = finetune(planner, plan_dataset, fine_cfg, out / "stage2")
    return ApplyResult(planner, stage1, stage2)


def apply(planner: Any, config: Any = None, *, qa_dataset: Sequence[dict], plan_dataset: Sequence[Any],
          output_dir: str | Path | None = None, overrides: Sequence[str] = ()) -> Any:
    """Geometry-aware pretraining (stage 1) then planning fine-tuning (stage 2) of ``planner``; returns it."""
    return run_apply(planner, config, qa_dataset=qa_dataset, plan_dataset=plan_dataset, output_dir=output_dir,
                     overrides=overrides).planner
