"""The typed schema of ``geovla reproduce``: the protocol's structure and types (a wrong key or value is named
with its full path). ``reproduce.yaml`` records the fixed protocol in full, so it states even the values that
equal a default: it was fixed before any result was looked at."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..quickstart.config import BackboneSettings, ScenesSettings
from ..recipe.config import Stage1Config, Stage2Config

__all__ = ["ReproduceConfig"]


@dataclass
class EvalSettings:
    held_out_map_scenes: int = 200  # scored scenes of the maps held out of training
    same_map_scenes: int = 300  # new scenes on the training maps (none trained on), all scored
    figures: int = 4  # turning / curved scenes in the qualitative figure
    bootstrap_draws: int = 2000


@dataclass
class QASettings:
    n: int = 3000  # per kind: static and dynamic Geo-QA at equal scale (Table 3)
    probe_n: int = 50  # held-out Geo-QA per kind (from the held-out maps' scenes) for the probe
    probe_max_new_tokens: int = 48


@dataclass
class TableSpec:
    planners: list[str] = field(default_factory=list)
    variants: list[str] = field(default_factory=list)  # Table 2's decoder-side alternatives
    backbones: list[str] = field(default_factory=list)  # the probe's backbones


@dataclass
class TablesSettings:
    table1: TableSpec = field(default_factory=TableSpec)
    table2: TableSpec = field(default_factory=TableSpec)
    table3: TableSpec = field(default_factory=TableSpec)
    probe: TableSpec = field(default_factory=TableSpec)


@dataclass
class ReproduceConfig:
    output_dir: str = "reproduce_out"
    data_seed: int = 0
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    scenes: ScenesSettings = field(default_factory=ScenesSettings)
    eval: EvalSettings = field(default_factory=EvalSettings)
    qa: QASettings = field(default_factory=QASettings)
    backbone: BackboneSettings = field(default_factory=BackboneSettings)
    pretrain: Stage1Config = field(default_factory=Stage1Config)
    finetune: Stage2Config = field(default_factory=Stage2Config)
    planners: dict[str, dict[str, Any]] = field(default_factory=dict)
    tables: TablesSettings = field(default_factory=TablesSettings)
    variants: dict[str, dict[str, Any]] = field(default_factory=dict)
