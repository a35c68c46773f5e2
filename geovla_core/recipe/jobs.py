"""The typed schema of ``geovla finetune`` and :func:`geovla_core.apply`: one job config, parsed once.

    output_dir: runs/finetune
    geo: false                  # true: stage 1 on data.qa first (apply), then stage 2
    planner: {name: recogdrive, config: {...}}    # a registered planner and its factory's config
    data: {scenes: DIR, split: train, qa: DIR}
    finetune: {...}             # a Stage2Config
    pretrain: {...}             # a Stage1Config (geo=true / apply); its backbone section is not used

:func:`geovla_core.apply` reads ``output_dir``, ``pretrain`` and ``finetune``; ``planner``, ``data`` and
``geo`` are read by the CLI, so the same file serves both.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

from .config import Stage1Config, Stage2Config

__all__ = ["DataSection", "FinetuneJob", "PlannerSection", "RLJob", "load_job", "load_rl_job"]


@dataclass
class PlannerSection:
    name: Optional[str] = None  # a registered planner (geovla plugins)
    config: dict[str, Any] = field(default_factory=dict)  # its factory's config (backbone, preset, decoder fields)


@dataclass
class DataSection:
    scenes: Optional[str] = None  # a scene dataset directory (geovla scenes build)
    split: Optional[str] = "train"  # scenes of this split only (None: all)
    qa: Optional[str] = None  # a Geo-QA directory, for geo=true


@dataclass
class FinetuneJob:
    output_dir: str = "runs/finetune"
    geo: bool = False  # true: stage 1 on data.qa first (geovla_core.apply), then stage 2
    planner: PlannerSection = field(default_factory=PlannerSection)
    data: DataSection = field(default_factory=DataSection)
    finetune: Stage2Config = field(default_factory=Stage2Config)
    pretrain: Stage1Config = field(default_factory=Stage1Config)

    def validate(self) -> FinetuneJob:
        self.finetune.validate()
        self.pretrain.validate()
        return self


def load_job(source: Any = None, overrides: Sequence[str] = ()) -> FinetuneJob:
    """A validated :class:`FinetuneJob` from a YAML path, a bundled config name, a dict or a job, plus overrides."""
    from ..config import load_config

    return load_config(FinetuneJob, source, overrides=overrides)


@dataclass
class RLPlannerSection:
    name: Optional[str] = None  # a registered planner
    pretrained: Optional[str] = None  # the stage-2 planner directory to improve (geovla finetune's output_dir/planner)
    config: dict[str, Any] = field(default_factory=dict)  # factory config when not pretrained (or its backbone)


@dataclass
class ScoringSection:
    workers: int = 1  # PDM scorer processes for the rewards


@dataclass
class RLJob:
    """``geovla rl``: the ``rl`` section is an :class:`~geovla_core.recipe.rl.RLConfig` source, typed by
    :func:`~geovla_core.recipe.rl.load_rl_config` (which applies its ``preset`` under the explicit keys)."""

    output_dir: str = "runs/rl"
    planner: RLPlannerSection = field(default_factory=RLPlannerSection)
    data: DataSection = field(default_factory=DataSection)
    rl: dict[str, Any] = field(default_factory=dict)
    scoring: ScoringSection = field(default_factory=ScoringSection)


def load_rl_job(source: Any = None, overrides: Sequence[str] = ()) -> RLJob:
    """A validated :class:`RLJob` (its ``rl`` section checked against :class:`~geovla_core.recipe.rl.RLConfig`)."""
    from ..config import load_config
    from .rl import load_rl_config

    job = load_config(RLJob, source, overrides=overrides)
    load_rl_config(job.rl)  # a wrong key or value is reported now, not after the planner is built
    return job
