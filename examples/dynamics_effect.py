"""DynVLA with and without dynamics tokens, identical stage-2 settings, on both held-out sets.

The quickstart's data and stage-2 settings (``effect_setup.py``, scaled by the options below), the tiny random
LLaVA-style backbone (no stage 1). DynVLA as the quickstart configures it, once as is and once with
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
import time

from effect_setup import HELD_OUT_MAPS, add_data_args, build_data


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
    add_data_args(ap, "runs/dynamics_effect")
    args = ap.parse_args()

    from geovla_core.quickstart.report import paired_difference
    from geovla_core.seeding import derive_seed

    t0 = time.perf_counter()
    data = build_data(args)
    rows: dict = {}
    latency: dict = {}
    results_tok: dict = {}
    seed = derive_seed(args.seed, "stage2", "dynvla")
    for label, extra in (("without dynamics tokens", {}), ("with dynamics tokens", {"dynamics_transitions": 2})):
        planner = data.stage2("dynvla", seed, extra, run=label.replace(" ", "_"))
        rows[label] = data.evaluate(f"DynVLA {label}", planner, seed)
        tok = planner.decoder.dynamics_tokenizer
        if tok is not None:
            results_tok[label] = {k: tokenizer_losses(tok, ds, data.evaluators[k].indices if k in data.evaluators else None)
                                  for k, ds in (("training scenes", data.train), *data.sets.items())}
        x = data.sets[HELD_OUT_MAPS][0].input
        planner.plan(x)
        t = time.perf_counter()
        for _ in range(20):
            planner.plan(x)
        latency[label] = (time.perf_counter() - t) / 20
    results: dict = {"args": vars(args), "train_scenes": len(data.train), "latency_s": latency,
                     "dynamics_tokenizer_losses": results_tok, "sets": {}}
    for k in data.evaluators:
        a, b = rows["with dynamics tokens"][k], rows["without dynamics tokens"][k]
        d, lo, hi = paired_difference(a, b)
        results["sets"][k] = {"pdms_without": b.summary["score"], "pdms_with": a.summary["score"],
                              "with_minus_without": {"mean": d, "ci95": [lo, hi]},
                              "n_invalid": [b.summary["n_invalid"], a.summary["n_invalid"]]}
        print(f"{k:26s} without {100 * b.summary['score']:5.1f}  with {100 * a.summary['score']:5.1f}"
              f"  diff {100 * d:+5.1f} [{100 * lo:+5.1f}, {100 * hi:+5.1f}]", flush=True)
    results["seconds"] = time.perf_counter() - t0
    data.write_results(results)


if __name__ == "__main__":
    main()
