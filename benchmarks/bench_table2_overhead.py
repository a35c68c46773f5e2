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
from pathlib import Path

import torch
from plan_timing import geo_vla_backbone, mean_tokens, time_plans


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=40)
    ap.add_argument("--scenes", type=int, default=24)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from geovla_core import get_registry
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
    phi_star = geo_vla_backbone(base, 3, work / "stage1")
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
        times, cpu = time_plans(planners, inputs, args.calls)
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
