"""The setting every paired planner study of ``examples/*_effect.py`` shares: the quickstart's data and stage-2
settings scaled to ``scenes`` / ``eval_scenes`` / ``epochs``, its tiny random backbone (no stage 1), and the
evaluators of the two held-out sets (new maps; the training maps' new scenes)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: the two held-out sets, in the order every study reports them
HELD_OUT_SETS = ("held-out maps", "training maps, new scenes")


@dataclass
class Study:
    cfg: Any  # the quickstart config with the study's overrides
    out: Path
    train: Any  # SceneDataset of the training split
    sets: dict[str, Any]  # held-out set name -> SceneDataset
    base_dir: Path  # the saved tiny backbone
    evaluators: dict[str, Any]  # held-out set name -> Evaluator over its seeded subset

    def backbone(self) -> Any:
        """A fresh copy of the study's backbone (each planner gets its own)."""
        from .pipeline import load_backbone

        return load_backbone(self.cfg, self.base_dir)

    def stage2_config(self, seed: int, **overrides: Any) -> dict[str, Any]:
        """The quickstart's stage-2 settings with ``seed`` and ``overrides`` (no progress bars)."""
        from .pipeline import _to_dict

        return {**_to_dict(self.cfg.finetune), "seed": seed, "progress": False, **overrides}

    def planner_config(self, name: str, **extra: Any) -> dict[str, Any]:
        """The quickstart's factory config of planner ``name`` with ``extra`` fields and a fresh backbone."""
        from .pipeline import _to_dict

        return {**_to_dict(self.cfg.planners)[name], **extra, "backbone": self.backbone()}


def prepare_study(out: str | Path, *, scenes: int, eval_scenes: int, epochs: int, seed: int) -> Study:
    """Build (or reuse) the scenes, same-map scenes and backbone under ``out``; the evaluators of both sets."""
    from ..scenes.dataset import SceneDataset
    from .config import load_quickstart_config
    from .evaluation import Evaluator, pick_eval_indices
    from .pipeline import build_same_map_scenes, build_scenes, make_backbone, tokenizer_corpus

    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    cfg = load_quickstart_config(overrides=[f"output_dir={out}", f"seed={seed}", f"scenes.n={scenes}",
                                            f"eval.same_map_scenes={eval_scenes}", f"eval.max_scenes={eval_scenes}",
                                            f"finetune.epochs={epochs}"])
    build_scenes(cfg, out / "scenes")
    build_same_map_scenes(cfg, out / "scenes_same_maps")
    sets = dict(zip(HELD_OUT_SETS, (SceneDataset(out / "scenes", split="holdout"),
                                    SceneDataset(out / "scenes_same_maps", split="train"))))
    corpus = tokenizer_corpus(out / "scenes", int(cfg.backbone.get("tokenizer_corpus", 500)), seed)
    base_dir = make_backbone(cfg, corpus, out / "backbone")
    evaluators = {k: Evaluator(ds, pick_eval_indices(len(ds), eval_scenes, seed), out / f"eval_{i}")
                  for i, (k, ds) in enumerate(sets.items())}
    return Study(cfg, out, SceneDataset(out / "scenes", split="train"), sets, base_dir, evaluators)
