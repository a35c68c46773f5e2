"""Table 2's inference-overhead column: plan() latency of the HD-map encoder, the lane-detection branch and
Geo-VLA, each as a ratio to the baseline planner, measured in one process with the calls interleaved.

For each planner (dynvla, recogdrive) on a tiny LLaVA-style backbone: the baseline; the same planner with
the HD-map encoder (the scene's map queried around the ego at every call, each polyline one extra
decoder token); with the lane-detection branch (a conv head on the camera image whose predictions the
decoder reads as extra tokens); and Geo-VLA (the baseline's decoder on Phi*, the backbone after a few
stage-1 steps with LoRA merged: same architecture). Weights need no training for a latency measurement.

    python benchmarks/bench_table2_overhead.py [--calls 40] [--scenes 24] [--threads 1]
"""

from __future__ import annotations

import argparse
import copy
import statistics
import tempfile
import time
from pathlib import Path

import torch


@torch.no_grad()
def mean_tokens(planner, inputs) -> float:
    """Mean number of action tokens a DynVLA decoder emits per input (extra tokens of a variant included)."""
    import dataclasses

    from geovla_core import images_to_tensor, stack_inputs

    counts = []
    for x in inputs:
        b = stack_inputs([x])
        feats = planner.backbone.encode(images_to_tensor(b["images"]), planner.prompts([x]))
        decoder = planner.decoder
        if hasattr(decoder, "inference_inputs"):  # a variant: its tokens appended as at inference
            feats = decoder.augment(dataclasses.replace(feats, side=decoder.inference_inputs([x])))[0]
            decoder = decoder.inner
        ids = decoder.generate(feats, torch.from_numpy(b["history"]), torch.from_numpy(b["ego_state"]),
                               torch.from_numpy(b["command"]))
        counts.append(len(ids[0]))
    return float(sum(counts) / len(counts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=40)
    ap.add_argument("--scenes", type=int, default=24)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from geovla_core import get_registry
    from geovla_core.recipe.stage1 import pretrain
    from geovla_core.recipe.synthetic import make_synthetic_geoqa
    from geovla_core.scenes.build import BuildConfig, build_dataset, bundled_map_files
    from geovla_core.scenes.camera import CameraConfig
    from geovla_core.scenes.dataset import SceneDataset
    from geovla_core.variants import add_variant

    work = Path(tempfile.mkdtemp(prefix="bench_table2_"))
    maps = [p for p in bundled_map_files() if "simple_4way" in p.name]
    build_dataset(BuildConfig(maps=maps, n=args.scenes, seed=0, include_logged=False,
                              camera=CameraConfig(height=64, width=128)), work / "scenes", overwrite=True)
    scenes = SceneDataset(work / "scenes", split="train")
    inputs = [scenes[i].input for i in range(len(scenes))]
    tiny = {"seed": 0, "image_size": 64, "patch_size": 8, "vision_hidden": 64, "llm_hidden": 96, "layers": 2,
            "vocab_size": 768}
    base = get_registry("backbone").get("llava")({"tiny": tiny})
    phi_star = pretrain(copy.deepcopy(base), make_synthetic_geoqa(32, 0), {
        "max_steps": 3, "device": "cpu", "progress": False, "tensorboard": False, "checkpoint_every": 0,
        "save_adapter": False, "save_merged": False, "data": {"batch_size": 8, "eval_size": 8}}, work / "stage1").backbone
    print(f"backbone: tiny llava (quickstart size), {sum(p.numel() for p in base.parameters()) / 1e6:.2f} M "
          f"parameters; {len(inputs)} scenes of simple_4way; {args.threads} thread(s); median of {args.calls} "
          f"interleaved plan() calls")
    sizes = {"dynvla": dict(d_model=64, num_layers=2, num_heads=4, dct_scale=2.0, max_coefficient=96, vocab_size=256),
             "recogdrive": dict(d_model=64, num_layers=4, num_heads=4, noise_repeats=4, initial_noise_scale=0.0)}
    print(f"\n{'planner':<12}{'variant':<18}{'wall ms':>10}{'wall ratio':>13}{'CPU ms':>10}{'CPU ratio':>13}"
          f"{'extra params':>14}")
    for name, size in sizes.items():
        factory = get_registry("planner").get(name)
        torch.manual_seed(0)
        baseline = factory({"backbone": base, **size})
        geo = factory({"backbone": phi_star, **size})
        geo.decoder.load_state_dict(baseline.decoder.state_dict())
        planners = {"baseline": baseline,
                    "HD map encoder": add_variant(copy.deepcopy(baseline), "hdmap", {}, [scenes]),
                    "Lane detection": add_variant(copy.deepcopy(baseline), "lanes", {}, [scenes]),
                    "Geo-VLA": geo}
        for p in planners.values():
            p.eval()
            p.plan(inputs[0])  # warm-up
        times = {k: [] for k in planners}
        cpu = {k: [] for k in planners}  # this thread's CPU time: far less sensitive to other load than wall time
        for i in range(args.calls):
            x = inputs[i % len(inputs)]
            order = list(planners.items())
            order = order[i % len(order):] + order[:i % len(order)]  # rotate so load drifts hit all alike
            for k, p in order:
                t0, c0 = time.perf_counter(), time.thread_time()
                p.plan(x)
                times[k].append(time.perf_counter() - t0)
                cpu[k].append(time.thread_time() - c0)
        ref, ref_cpu = statistics.median(times["baseline"]), statistics.median(cpu["baseline"])
        n_base = sum(q.numel() for q in baseline.decoder.parameters())
        tokens = {k: mean_tokens(p, inputs[: args.calls]) for k, p in planners.items()} if name == "dynvla" else {}
        for k, ts in times.items():
            extra = sum(q.numel() for q in planners[k].decoder.parameters()) - n_base
            med, med_cpu = statistics.median(ts), statistics.median(cpu[k])
            note = ""
            if tokens:  # autoregressive: the cost follows how many tokens each plan decodes
                per, per_ref = med_cpu / tokens[k], ref_cpu / tokens["baseline"]
                note = f"   {tokens[k]:.2f} tokens/plan, CPU per token {per / per_ref:.3f}x"
            print(f"{name:<12}{k:<18}{1e3 * med:>10.2f}{med / ref:>12.3f}x{1e3 * med_cpu:>10.2f}"
                  f"{med_cpu / ref_cpu:>12.3f}x{extra:>14,}{note}")


if __name__ == "__main__":
    main()
