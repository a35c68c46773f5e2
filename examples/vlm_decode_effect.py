"""DynVLA's separate token decoder vs decoding with the VLM itself (``decode_with_backbone``), identical stage 2.

The quickstart's data and stage-2 settings (scaled by the overrides below), its tiny random LLaVA-style backbone
(no stage 1). DynVLA as the quickstart configures it, once with the separate decoder (a small transformer
cross-attending to F) and once with ``decode_with_backbone=true`` (the backbone's LLM continues the prompt with
the FAST tokens as new vocabulary rows; psi = those rows and the conditioning MLPs). Stage 2 runs without the
feature cache for both (the VLM decoding reads the prompt's LLM inputs, which the cache does not hold, and the
cache's fp16 features would make the settings differ). Prints and writes ``results.json``: PDMS of each on both
held-out sets, the per-scene paired difference (each variant minus the separate decoder) with its 95 % bootstrap
interval, and ``plan()`` latency of each (interleaved calls in one process). ``--variants separate,vlm,vlm-lora``
adds the VLM decoding with a rank-16 decoder-LoRA on the LLM.

    nice -n 10 python examples/vlm_decode_effect.py --out runs/vlm_decode_effect [--scenes 500] [--eval 150]
"""

from __future__ import annotations

import argparse
import time

from effect_setup import add_data_args, build_data, run_example

VARIANTS = {"separate": ("separate decoder", {}), "vlm": ("VLM decodes", {"decode_with_backbone": True}),
            "vlm-lora": ("VLM decodes + decoder-LoRA r16", {"decode_with_backbone": True, "decoder_lora_rank": 16})}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_data_args(ap, "runs/vlm_decode_effect")
    ap.add_argument("--latency-calls", type=int, default=20)
    ap.add_argument("--variants", default="separate,vlm",
                    help=f"comma-separated, from {', '.join(VARIANTS)}; each is compared with 'separate'")
    args = ap.parse_args()
    names = ["separate"] + [v for v in args.variants.split(",") if v and v != "separate"]
    unknown = [v for v in names if v not in VARIANTS]
    if unknown:
        ap.error(f"unknown variant(s) {', '.join(unknown)}; known: {', '.join(VARIANTS)}")
    variants = [VARIANTS[v] for v in names]

    from omegaconf import OmegaConf

    from geovla_core.plugins import get_registry
    from geovla_core.quickstart.pipeline import load_backbone
    from geovla_core.quickstart.report import paired_difference
    from geovla_core.recipe.stage2 import finetune
    from geovla_core.seeding import derive_seed, isolated_rng

    t0 = time.perf_counter()
    data = build_data(args)
    out, train, sets, evaluators = data.out, data.train, data.sets, data.evaluators
    planner_configs = OmegaConf.to_container(data.cfg.planners, resolve=True)
    # the quickstart's stage 2 without the feature cache, for both arms (see the module docstring)
    fine = {**OmegaConf.to_container(data.cfg.finetune, resolve=True), "progress": False, "cache": {"enabled": False}}
    rows: dict = {}
    planners: dict = {}
    stage2: dict = {}
    seed = derive_seed(args.seed, "stage2", "dynvla")
    for label, extra in variants:
        with isolated_rng(seed):
            planner = get_registry("planner").get("dynvla")({**planner_configs["dynvla"], **extra,
                                                            "backbone": load_backbone(data.cfg, data.backbone_dir)})
        t = time.perf_counter()
        res = finetune(planner, train, {**fine, "seed": seed}, out / "stage2" / label.replace(" ", "_"))
        stage2[label] = {"trainable_parameters": res.trainable_parameters, "steps": res.steps,
                         "final_loss": res.history[-1]["loss"], "seconds": time.perf_counter() - t}
        rows[label] = data.evaluate(f"DynVLA {label}", planner, seed)
        for k, row in rows[label].items():
            print(f"{label:18s} {k:26s} PDMS {100 * row.summary['score']:5.1f}", flush=True)
        planners[label] = planner
    x = sets["held-out maps"][0].input
    latency = {label: [] for label in planners}
    for p in planners.values():
        p.plan(x)
    for _ in range(args.latency_calls):  # interleaved, so load changes hit both alike
        for label, p in planners.items():
            t = time.perf_counter()
            p.plan(x)
            latency[label].append(time.perf_counter() - t)
    latency_s = {k: sum(v) / len(v) for k, v in latency.items()}
    sep = variants[0][0]
    results: dict = {"args": vars(args), "train_scenes": len(train), "stage2": stage2, "latency_s": latency_s,
                     "latency_ratio_over_separate": {k: v / latency_s[sep] for k, v in latency_s.items()},
                     "sets": {}}
    for k in evaluators:
        b = rows[sep][k]
        entry = results["sets"][k] = {"n_scenes": b.summary["n_scenes"], "pdms": {}, "minus_separate": {},
                                      "n_invalid": {}, "scene_scores": {}}
        for label, _ in variants:
            a = rows[label][k]
            entry["pdms"][label], entry["n_invalid"][label] = a.summary["score"], a.summary["n_invalid"]
            entry["scene_scores"][label] = {t: (v if v == v else None) for t, v in a.scene_scores.items()}  # NaN: invalid
            if label == sep:
                continue
            d, lo, hi = paired_difference(a, b)
            entry["minus_separate"][label] = {"mean": d, "ci95": [lo, hi]}
            print(f"{k:26s} separate {100 * b.summary['score']:5.1f}  {label} {100 * a.summary['score']:5.1f}"
                  f"  diff {100 * d:+5.1f} [{100 * lo:+5.1f}, {100 * hi:+5.1f}]", flush=True)
    results["seconds"] = time.perf_counter() - t0
    data.write_results(results)


if __name__ == "__main__":
    run_example(main)
