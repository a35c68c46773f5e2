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

from effect_setup import add_data_args, build_data, run_example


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

    from geovla_core.seeding import derive_seed

    t0 = time.perf_counter()
    data = build_data(args)
    rows: dict = {}
    planners: dict = {}
    results_tok: dict = {}
    seed = derive_seed(args.seed, "stage2", "dynvla")
    for label, extra in (("without dynamics tokens", {}), ("with dynamics tokens", {"dynamics_transitions": 2})):
        planner = planners[label] = data.stage2("dynvla", seed, extra, run=label.replace(" ", "_"))
        rows[label] = data.evaluate(f"DynVLA {label}", planner, seed)
        tok = planner.decoder.dynamics_tokenizer
        if tok is not None:
            results_tok[label] = {k: tokenizer_losses(tok, ds, data.evaluators[k].indices if k in data.evaluators else None)
                                  for k, ds in (("training scenes", data.train), *data.sets.items())}
    results: dict = {"args": vars(args), "train_scenes": len(data.train), "latency_s": data.latency(planners),
                     "dynamics_tokenizer_losses": results_tok,
                     "sets": data.paired(rows, "with dynamics tokens", "without dynamics tokens")}
    results["seconds"] = time.perf_counter() - t0
    data.write_results(results)


if __name__ == "__main__":
    run_example(main)
