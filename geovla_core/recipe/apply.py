"""``geovla_core.apply``: turn any planner that satisfies the planner contract into its Geo-VLA version.

    geo_planner = geovla_core.apply(planner, "finetune_tiny", qa_dataset=qa, plan_dataset=scenes)

1. :func:`geovla_core.planner.check_planner` (duck-typed: nothing has to be inherited);
2. stage 1 (:func:`geovla_core.recipe.stage1.pretrain`) adapts ``planner.backbone`` on Geo-QA with
   LoRA + projection heads, the decoder passed as ``frozen``; the merged Phi* (heads discarded)
   replaces ``planner.backbone``;
3. stage 2 (:func:`geovla_core.recipe.stage2.finetune`) trains only ``planner.decoder`` with its own
   loss, Phi* frozen.

The planner is changed in place and returned; ``plan(PlanningInput) -> Trajectory`` is untouched.
``config``: a :class:`~geovla_core.recipe.jobs.FinetuneJob` source (a YAML path, a bundled config name such as
``"finetune_tiny"``, a dict or a job); apply reads ``output_dir``, ``pretrain`` and ``finetune`` (``planner``,
``data`` and ``geo`` are read by ``geovla finetune``, so the same file serves both).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import ValidationError
from ..planner import check_planner
from .jobs import load_job


@dataclass
class ApplyResult:
    planner: Any
    stage1: Any  # geovla_core.recipe.stage1.Stage1Result
    stage2: Any  # geovla_core.recipe.stage2.Stage2Result


def run_apply(planner: Any, config: Any = None, *, qa_dataset: Sequence[dict], plan_dataset: Sequence[Any],
              output_dir: str | Path | None = None, overrides: Sequence[str] = ()) -> ApplyResult:
    """:func:`apply`, returning both stages' results as well."""
    from .stage1 import pretrain
    from .stage2 import finetune

    check_planner(planner)
    job = load_job(config, overrides)
    out = Path(output_dir or job.output_dir)
    if qa_dataset is None or len(qa_dataset) == 0:
        raise ValidationError("apply() needs a non-empty qa_dataset (Geo-QA samples) for stage 1")
    stage1 = pretrain(planner.backbone, qa_dataset, job.pretrain, out / "stage1", frozen=[planner.decoder])
    try:
        planner.backbone = stage1.backbone  # Phi*: LoRA merged, projection heads discarded
    except AttributeError as exc:
        raise ValidationError(f"{type(planner).__name__}.backbone cannot be replaced by Phi* ({exc}); "
                              f"make it a plain attribute") from None
    stage2 = finetune(planner, plan_dataset, job.finetune, out / "stage2")
    return ApplyResult(planner, stage1, stage2)


def apply(planner: Any, config: Any = None, *, qa_dataset: Sequence[dict], plan_dataset: Sequence[Any],
          output_dir: str | Path | None = None, overrides: Sequence[str] = ()) -> Any:
    """Geometry-aware pretraining (stage 1) then planning fine-tuning (stage 2) of ``planner``; returns it."""
    return run_apply(planner, config, qa_dataset=qa_dataset, plan_dataset=plan_dataset, output_dir=output_dir,
                     overrides=overrides).planner
