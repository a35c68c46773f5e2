"""The typed schema of ``geovla quickstart``: the single source of its own defaults.

The bundled ``quickstart.yaml`` (package data) is merged over it and holds only the stage-1, stage-2 and
planner settings the quickstart changes from their schemas' defaults; ``key=value`` overrides come last.
Measurements behind the values: docs/experiments/2026-12-15-quickstart-settings.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from ..recipe.config import Stage1Config, Stage2Config

__all__ = ["QuickstartConfig", "load_quickstart_config"]

DEFAULT_CONFIG = "quickstart"  # geovla_core/configs/quickstart.yaml


@dataclass
class ScenesSettings:
    n: int = 1400  # training + held-out scenes, logged CommonRoad traffic first
    # maps kept out of training entirely: their scenes are the held-out-map evaluation set
    holdout: list[str] = field(default_factory=lambda: ["fabriksgatan", "USA_Peach-4_8_T-1"])
    workers: int = 2
    include_logged: bool = True  # false: generated scenes only (a tiny run then still reaches every map)


@dataclass
class EvalSettings:
    max_scenes: int = 200  # held-out maps' scenes scored (all of them if fewer)
    # new generated scenes on the training maps (seed + 1, none trained on), NAVSIM's protocol; 0: none
    same_map_scenes: int = 300
    figures: int = 4  # bird's-eye figures of turning scenes per planner
    # each planner scored again with every camera image uniform gray: do its plans depend on the camera?
    blank_image_rows: bool = False


@dataclass
class QASettings:
    n: int = 1000  # balanced Geo-QA samples (200 per category)
    kind: str = "static"


@dataclass
class BackboneSettings:
    """A tiny random LLaVA-style backbone (geovla-adapter-hf), shared by both planners."""

    name: str = "llava"
    tokenizer_corpus: int = 500  # static + dynamic Geo-QA texts per kind for the tokenizer, drawn apart from qa.n
    tiny: dict[str, Any] = field(default_factory=lambda: dict(
        seed=0, image_size=64, patch_size=8, vision_hidden=64, llm_hidden=96, layers=2, vocab_size=768))


@dataclass
class QuickstartConfig:
    seed: int = 0
    output_dir: str = "quickstart_out"
    device: str = "cpu"
    scenes: ScenesSettings = field(default_factory=ScenesSettings)
    eval: EvalSettings = field(default_factory=EvalSettings)
    qa: QASettings = field(default_factory=QASettings)
    backbone: BackboneSettings = field(default_factory=BackboneSettings)
    pretrain: Stage1Config = field(default_factory=Stage1Config)  # stage 1 (Geo-VLA rows only)
    finetune: Stage2Config = field(default_factory=Stage2Config)  # stage 2, identical for baseline and Geo-VLA
    planners: dict[str, dict[str, Any]] = field(default_factory=dict)  # registered planner -> factory config

    def validate(self) -> QuickstartConfig:
        from ..errors import ConfigError

        checks = [(self.scenes.n >= 1, "scenes.n must be >= 1"), (self.scenes.workers >= 1, "scenes.workers must be >= 1"),
                  (self.qa.n >= 1, "qa.n must be >= 1"), (self.qa.kind in ("static", "dynamic"), "qa.kind must be static or dynamic"),
                  (self.eval.max_scenes >= 1, "eval.max_scenes must be >= 1"),
                  (self.eval.same_map_scenes >= 0, "eval.same_map_scenes must be >= 0"),
                  (self.eval.figures >= 0, "eval.figures must be >= 0")]
        problems = [msg for ok, msg in checks if not ok]
        if problems:
            raise ConfigError("invalid quickstart config: " + "; ".join(problems))
        self.pretrain.validate()
        self.finetune.validate()
        return self


def load_quickstart_config(path: str | Path | None = None, overrides: Sequence[str] = ()) -> Any:
    """The quickstart config: the schema, the bundled ``quickstart.yaml``, an optional YAML, dotlist overrides.

    Returned as a typed OmegaConf node (attribute access, unknown keys and wrong types refused on assignment)."""
    from ..config import load_node

    return load_node(QuickstartConfig, DEFAULT_CONFIG, path, overrides=overrides)
