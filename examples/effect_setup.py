"""What the effect examples share (``dynamics_effect.py``, ``past_frame_effect.py``, ``rl_effect.py``): the
quickstart's data, stage 2, the paired comparison on both held-out sets and the planning latency.

The quickstart's configuration (geovla_core/configs/quickstart.yaml) scaled by the command line: scenes on
the bundled maps (two maps held out), a second held-out set of new scenes on the training maps, the tiny
random LLaVA-style backbone (no stage 1: the baseline backbone), an evaluator on each held-out set, and
stage 2 of a planner with the quickstart's settings. The examples run as scripts, so this folder is on
``sys.path`` and they ``import effect_setup``.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

HELD_OUT_MAPS, SAME_MAPS = "held-out maps", "training maps, new scenes"


def run_example(main: Any) -> None:
    """Run an effect example's ``main``: a geovla error (data too small for a Geo-QA category, a bad option
    value) is one line on stderr and exit status 1, as from the ``geovla`` command."""
    from geovla_core.errors import GeovlaError

    try:
        main()
    except GeovlaError as exc:
        sys.exit(f"{Path(sys.argv[0]).name}: error: {exc}")


def add_data_args(ap: argparse.ArgumentParser, out: str) -> None:
    """The options every effect example takes: output folder, data sizes, stage-2 epochs, seed."""
    ap.add_argument("--out", default=out)
    ap.add_argument("--scenes", type=int, default=500)
    ap.add_argument("--eval", type=int, default=150, help="scenes per held-out set")
    ap.add_argument("--epochs", type=int, default=30, help="stage-2 epochs (the quickstart's 30)")
    ap.add_argument("--seed", type=int, default=0)


@dataclass
class EffectData:
    """The built data, the saved baseline backbone and the evaluators of one effect run."""

    cfg: Any
    out: Path
    train: Any  # SceneDataset of the training scenes
    sets: dict[str, Any]  # held-out set name -> SceneDataset
    evaluators: dict[str, Any]  # held-out set name -> Evaluator
    backbone_dir: Path

    def stage2(self, name: str, seed: int, extra: dict[str, Any] | None = None, run: str | None = None) -> Any:
        """Planner ``name`` (the quickstart's config, updated by ``extra``) on a fresh copy of the baseline
        backbone after stage 2 with the quickstart's settings; built and trained under ``seed``."""
        from omegaconf import OmegaConf

        from geovla_core.plugins import get_registry
        from geovla_core.quickstart.pipeline import load_backbone
        from geovla_core.recipe.stage2 import finetune
        from geovla_core.seeding import isolated_rng

        with isolated_rng(seed):
            planner = get_registry("planner").get(name)({**OmegaConf.to_container(self.cfg.planners, resolve=True)[name],
                                                        **(extra or {}),
                                                        "backbone": load_backbone(self.cfg, self.backbone_dir)})
        fine = {**OmegaConf.to_container(self.cfg.finetune, resolve=True), "seed": seed, "progress": False}
        fine.setdefault("cache", {})["dir"] = str(self.out / "feature_cache")
        finetune(planner, self.train, fine, self.out / "stage2" / (run or name))
        return planner

    def evaluate(self, label: str, planner: Any, seed: int) -> dict[str, Any]:
        """The planner's scores on each held-out set (each evaluation under the same derived seed)."""
        from geovla_core.seeding import derive_seed, isolated_rng

        scores = {}
        for k, ev in self.evaluators.items():
            with isolated_rng(derive_seed(seed, "eval")):
                scores[k] = ev.evaluate_planner(label, planner)[0]
        return scores

    def plan_input(self, planner: Any, name: str = HELD_OUT_MAPS, index: int = 0) -> Any:
        """Sample ``index`` of held-out set ``name`` as ``planner`` reads it (with the earlier front frames of a
        planner declaring them, rendered by the scene dataset)."""
        from geovla_core.recipe.plan_samples import planner_dataset

        return planner_dataset(self.sets[name], planner)[index].input

    def latency(self, planners: dict[str, Any], calls: int = 20) -> dict[str, float]:
        """Mean ``plan()`` seconds of each planner on one held-out input (built once per planner, not timed),
        the calls interleaved so that load changes hit every planner alike."""
        import time

        inputs = {label: self.plan_input(p) for label, p in planners.items()}
        for label, p in planners.items():
            p.plan(inputs[label])  # warm-up
        spent = {label: 0.0 for label in planners}
        for _ in range(calls):
            for label, p in planners.items():
                t = time.perf_counter()
                p.plan(inputs[label])
                spent[label] += time.perf_counter() - t
        return {label: v / calls for label, v in spent.items()}

    def paired(self, rows: dict[str, dict[str, Any]], with_label: str, without_label: str) -> dict[str, Any]:
        """Per held-out set: PDMS of both arms, the per-scene paired difference (with minus without) and its 95 %
        bootstrap interval, invalid counts; one printed line per set."""
        from geovla_core.quickstart.report import paired_difference

        out = {}
        for k in self.evaluators:
            a, b = rows[with_label][k], rows[without_label][k]
            d, lo, hi = paired_difference(a, b)
            out[k] = {"n_scenes": b.summary["n_scenes"], "pdms_without": b.summary["score"],
                      "pdms_with": a.summary["score"], "with_minus_without": {"mean": d, "ci95": [lo, hi]},
                      "n_invalid": [b.summary["n_invalid"], a.summary["n_invalid"]]}
            print(f"{k:26s} without {100 * b.summary['score']:5.1f}  with {100 * a.summary['score']:5.1f}"
                  f"  diff {100 * d:+5.1f} [{100 * lo:+5.1f}, {100 * hi:+5.1f}]", flush=True)
        return out

    def write_results(self, results: dict[str, Any]) -> None:
        (self.out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
        print(json.dumps(results, indent=2))


def build_data(args: argparse.Namespace) -> EffectData:
    """Build the scenes of both held-out sets and the baseline backbone under ``args.out`` (one torch thread)."""
    import torch

    from geovla_core.quickstart.evaluation import Evaluator, pick_eval_indices
    from geovla_core.quickstart.pipeline import (build_same_map_scenes, build_scenes, load_quickstart_config,
                                                 make_backbone, tokenizer_corpus)
    from geovla_core.scenes.dataset import SceneDataset

    torch.set_num_threads(1)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").unlink(missing_ok=True)
    cfg = load_quickstart_config(overrides=[f"output_dir={out}", f"seed={args.seed}", f"scenes.n={args.scenes}",
                                            f"eval.same_map_scenes={args.eval}", f"eval.max_scenes={args.eval}",
                                            f"finetune.epochs={args.epochs}"])
    build_scenes(cfg, out / "scenes")
    build_same_map_scenes(cfg, out / "scenes_same_maps")
    train = SceneDataset(out / "scenes", split="train")
    sets = {HELD_OUT_MAPS: SceneDataset(out / "scenes", split="holdout"),
            SAME_MAPS: SceneDataset(out / "scenes_same_maps", split="train")}
    corpus = tokenizer_corpus(out / "scenes", int(cfg.backbone.get("tokenizer_corpus", 500)), args.seed)
    backbone_dir = make_backbone(cfg, corpus, out / "backbone")
    evaluators = {k: Evaluator(ds, pick_eval_indices(len(ds), args.eval, args.seed), out / f"eval_{i}")
                  for i, (k, ds) in enumerate(sets.items())}
    return EffectData(cfg, out, train, sets, evaluators, backbone_dir)
