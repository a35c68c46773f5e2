"""DynVLA with and without dynamics tokens, identical stage-2 settings, on both held-out sets.

The quickstart's data and stage-2 settings (scaled by the overrides below), the tiny random LLaVA-style
backbone (no stage 1). DynVLA as the quickstart configures it, once as is and once with
``dynamics_transitions=2``: ``<BOD>`` 16 dynamics codes ``<EOD>`` ``<BOA>`` actions ``<EOA>``, the codes from
DynVLA's dynamics tokenizer (an encoder over adjacent front-camera frames at 0/1/2 s with separate ego and
environment VQ codebooks, the ego codes regularised by the ground-truth ego action, decoders of the future
image and bird's-eye map conditioned on the current ones), fitted on the training scenes by stage 2. Prints
and writes ``results.json``: PDMS of each, the per-scene paired difference (with minus without) and its 95 %
bootstrap interval on each held-out set, the dynamics tokenizer's losses on the training and held-out scenes
(how well its codes describe unseen futures), and the decoding latency of each.

    nice -n 10 python examples/dynamics_effect.py --out runs/dynamics_effect [--scenes 500] [--eval 150]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def tokenizer_losses(tok, dataset, indices=None, limit: int = 200) -> dict[str, float]:
    """The fitted dynamics tokenizer's losses (image MSE, BEV BCE, VQ, ego action) on up to ``limit`` scenes."""
    import torch

    from geovla_plugin_dynvla.processing_dynamics import dynamics_targets

    idx = list(indices if indices is not None else range(len(dataset)))[:limit]
    data = {k: torch.from_numpy(v) for k, v in dynamics_targets([dataset.scene(i, load_image=False) for i in idx]).items()}
    with torch.no_grad():
        out = tok.loss(data["images"], data["bev"], data["actions"])
        # the same losses when the codes are not read: each future predicted as the current frame
        still = {"image": float(torch.nn.functional.mse_loss(data["images"][:, :-1], data["images"][:, 1:]))}
    return {**{k: float(v) for k, v in out.items()}, "copy_current_image_mse": still["image"], "scenes": len(idx)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/dynamics_effect")
    ap.add_argument("--scenes", type=int, default=500)
    ap.add_argument("--eval", type=int, default=150, help="scenes per held-out set")
    ap.add_argument("--epochs", type=int, default=30, help="stage-2 epochs (the quickstart's 30)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    import torch

    from geovla_core.plugins import get_registry
    from geovla_core.quickstart.evaluation import Evaluator, pick_eval_indices
    from geovla_core.quickstart.pipeline import (
        _to_dict, build_same_map_scenes, build_scenes, load_backbone, load_quickstart_config, make_backbone,
        tokenizer_corpus)
    from geovla_core.quickstart.report import paired_difference
    from geovla_core.recipe.stage2 import finetune
    from geovla_core.scenes.dataset import SceneDataset
    from geovla_core.seeding import derive_seed, isolated_rng

    torch.set_num_threads(1)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").unlink(missing_ok=True)
    cfg = load_quickstart_config(overrides=[f"output_dir={out}", f"seed={args.seed}", f"scenes.n={args.scenes}",
                                            f"eval.same_map_scenes={args.eval}", f"eval.max_scenes={args.eval}",
                                            f"finetune.epochs={args.epochs}"])
    t0 = time.perf_counter()
    build_scenes(cfg, out / "scenes")
    build_same_map_scenes(cfg, out / "scenes_same_maps")
    train = SceneDataset(out / "scenes", split="train")
    sets = {"held-out maps": SceneDataset(out / "scenes", split="holdout"),
            "training maps, new scenes": SceneDataset(out / "scenes_same_maps", split="train")}
    corpus = tokenizer_corpus(out / "scenes", int(cfg.backbone.get("tokenizer_corpus", 500)), args.seed)
    base_dir = make_backbone(cfg, corpus, out / "backbone")
    evaluators = {k: Evaluator(ds, pick_eval_indices(len(ds), args.eval, args.seed), out / f"eval_{i}")
                  for i, (k, ds) in enumerate(sets.items())}
    rows: dict = {}
    latency: dict = {}
    results_tok: dict = {}
    seed = derive_seed(args.seed, "stage2", "dynvla")
    for label, extra in (("without dynamics tokens", {}), ("with dynamics tokens", {"dynamics_transitions": 2})):
        with isolated_rng(seed):
            planner = get_registry("planner").get("dynvla")({**_to_dict(cfg.planners)["dynvla"], **extra,
                                                            "backbone": load_backbone(cfg, base_dir)})
        fine = {**_to_dict(cfg.finetune), "seed": seed, "progress": False}
        fine.setdefault("cache", {})["dir"] = str(out / "feature_cache")
        finetune(planner, train, fine, out / "stage2" / label.replace(" ", "_"))
        rows[label] = {}
        for k, ev in evaluators.items():
            with isolated_rng(derive_seed(seed, "eval")):
                rows[label][k] = ev.evaluate_planner(f"DynVLA {label}", planner)[0]
        tok = planner.decoder.dynamics_tokenizer
        if tok is not None:
            results_tok[label] = {k: tokenizer_losses(tok, ds, evaluators[k].indices if k in evaluators else None)
                                  for k, ds in (("training scenes", train), *sets.items())}
        x = sets["held-out maps"][0].input
        planner.plan(x)
        t = time.perf_counter()
        for _ in range(20):
            planner.plan(x)
        latency[label] = (time.perf_counter() - t) / 20
    results: dict = {"args": vars(args), "train_scenes": len(train), "latency_s": latency,
                     "dynamics_tokenizer_losses": results_tok, "sets": {}}
    for k in evaluators:
        a, b = rows["with dynamics tokens"][k], rows["without dynamics tokens"][k]
        d, lo, hi = paired_difference(a, b)
        results["sets"][k] = {"pdms_without": b.summary["score"], "pdms_with": a.summary["score"],
                              "with_minus_without": {"mean": d, "ci95": [lo, hi]},
                              "n_invalid": [b.summary["n_invalid"], a.summary["n_invalid"]]}
        print(f"{k:26s} without {100 * b.summary['score']:5.1f}  with {100 * a.summary['score']:5.1f}"
              f"  diff {100 * d:+5.1f} [{100 * lo:+5.1f}, {100 * hi:+5.1f}]", flush=True)
    results["seconds"] = time.perf_counter() - t0
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
