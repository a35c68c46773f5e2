"""DynVLA decoding latency with and without the key/value cache (same process, interleaved calls).

Both paths decode the same inputs with the same weights; the script checks that they choose the same tokens
and prints the median latency of each and their ratio. The decoder is randomly initialised with noisy token
embeddings so that it writes long sequences (the cache matters more the longer the sequence).

    python benchmarks/bench_dynvla_kv_cache.py [--calls 20] [--batch 8] [--d-model 256] [--layers 4] [--threads 1]

``--vlm``: the VLM decodes (``decode_with_backbone``) on a tiny random LLaVA-style backbone whose LLM has
width ``--d-model`` and ``--layers`` layers (geovla-adapter-hf); the cache then also holds the prompt's
image and text tokens, which the uncached path recomputes every step.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--d-model", type=int, default=256)
    ap.add_argument("--layers", type=int, default=4)
    ap.add_argument("--ffn-type", default="swiglu", choices=["gelu", "swiglu"])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--vlm", action="store_true", help="decode with the backbone's LLM (decode_with_backbone)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    from geovla_plugin_dynvla import build_planner

    from geovla_core import images_to_tensor, stack_inputs
    from geovla_core.testing import TinyBackbone, planning_dataset

    torch.manual_seed(0)
    if args.vlm:
        from geovla_adapter_hf import build_tiny_backbone

        backbone = build_tiny_backbone("llava", seed=0, image_size=32, patch_size=8, llm_hidden=args.d_model,
                                       layers=args.layers).eval()
        planner = build_planner({"backbone": backbone, "decode_with_backbone": True}).eval()
    else:
        backbone = TinyBackbone().eval()
        planner = build_planner({"backbone": backbone, "d_model": args.d_model, "num_layers": args.layers,
                                 "num_heads": 8, "ffn_dim": 4 * args.d_model, "ffn_type": args.ffn_type}).eval()
    with torch.no_grad():
        (planner.decoder.embed_rows if args.vlm else planner.decoder.token_emb).weight.normal_(0, 0.5)
    samples = planning_dataset(args.batch, seed=0)
    inputs = [s[0] for s in samples]
    b = stack_inputs(inputs)
    with torch.no_grad():
        feats = backbone.encode(images_to_tensor(b["images"]), planner.prompts(inputs))
    x = (feats, torch.from_numpy(b["history"]), torch.from_numpy(b["ego_state"]), torch.from_numpy(b["command"]))
    dec = planner.decoder
    a, c = dec.decode_tokens(*x, use_cache=True), dec.decode_tokens(*x, use_cache=False)
    assert torch.equal(a, c), "cached and uncached decoding chose different tokens"
    times: dict[bool, list[float]] = {True: [], False: []}
    for i in range(args.calls):
        for use_cache in ((True, False) if i % 2 == 0 else (False, True)):
            t0 = time.perf_counter()
            dec.decode_tokens(*x, use_cache=use_cache)
            times[use_cache].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    what = (f"VLM decodes (tiny LLaVA, LLM width {args.d_model}, {args.layers} layers, prompt "
            f"{feats.hidden_states.shape[1]} tokens)" if args.vlm else
            f"separate decoder d_model {args.d_model}  layers {args.layers}  ffn {args.ffn_type}")
    print(f"decoded tokens per sample (incl. <EOA>): {a.shape[1]}  batch {args.batch}  {what}  threads {args.threads}")
    print(f"with cache    {med[True] * 1e3:8.2f} ms / call (median of {args.calls})")
    print(f"without cache {med[False] * 1e3:8.2f} ms / call")
    print(f"latency ratio cached / uncached: {med[True] / med[False]:.3f}  (speed-up {med[False] / med[True]:.2f}x)")


if __name__ == "__main__":
    main()
