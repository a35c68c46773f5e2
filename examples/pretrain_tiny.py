"""Stage 1 on a tiny random LLaVA-style backbone with Geo-QA built from the bundled sample maps (CPU, minutes).

    python examples/pretrain_tiny.py [--work runs/pretrain_tiny] [--geoqa DIR] [key=value ...]

1. ``geovla scenes build --n 10000`` + ``geovla qa build --n 12000`` on the maps shipped in
   geovla_core/data/maps (7,454 distinct camera views; ~6.5 min once with 2 workers, cached in --work), or
   ``--geoqa`` an existing Geo-QA directory, or ``--synthetic`` for drawn road views;
2. the quickstart's tiny CLIP + Llama LLaVA backbone (``backbone.config.tiny`` of the config: 64x64 images,
   patch 8, widths 64/96, 2 layers, tokenizer trained on the QA text);
3. ``pretrain`` with geovla_core/configs/pretrain_tiny.yaml (= the quickstart's ``pretrain:``) plus
   ``EXAMPLE_OVERRIDES`` below; prints held-out image-to-text retrieval (Recall@1, @5, @10 over the 256
   held-out samples, and Recall@1 within the sample's category, each against its exact chance level),
   text-to-image Recall@1 and the held-out QA loss, before and after.

What it measured (retrieval 3.4-5.8x chance at Recall@1 over three seeds, every run and what did not
help): docs/experiments/2026-12-14-stage1-tiny-retrieval.md.
"""

from __future__ import annotations

import argparse
import json
import time
from importlib.resources import files
from pathlib import Path


def geoqa_from_maps(work: Path, scenes: int, samples: int, seed: int, workers: int = 1):
    from geovla_core.cli.main import main as geovla
    from geovla_core.qa.dataset import GeoQADataset

    scene_dir, qa_dir = work / "scenes", work / "geoqa"
    if not (scene_dir / "scenes.jsonl").exists() and not any(scene_dir.glob("*.jsonl")):
        assert geovla(["scenes", "build", "--out", str(scene_dir), "--n", str(scenes), "--seed", str(seed),
                       "--workers", str(workers), "--overwrite"]) == 0
    if not (qa_dir / "geo_qa.jsonl").exists():
        assert geovla(["qa", "build", "--scenes", str(scene_dir), "--out", str(qa_dir), "--n", str(samples),
                       "--seed", str(seed)]) == 0
    return GeoQADataset(qa_dir)


# On top of pretrain_tiny.yaml (which stays the quickstart's stage 1): a 4x4 grid Pool of the vision tokens
# (the mean of a random tiny tower is nearly the same vector for every image), pooled features standardised
# by their training statistics, LoRA also on the patch-embedding conv, 64 in-batch negatives, the QA term on
# every fourth step (a QA step costs ~3x a contrastive one) for 4 epochs, 256 held out by image so the
# retrieval numbers mean something. Later key=value arguments win.
EXAMPLE_OVERRIDES = ("backbone.config.vision_pool=grid", "backbone.config.pool_grid=4", "data.eval_size=256",
                     "data.batch_size=64", "data.split=image", "heads.standardize=true", "loss.qa_every=4",
                     "lora.extra_targets=[model.model.vision_tower.embeddings.patch_embedding]",
                     "epochs=4", "eval_every=0", "log_every=1")  # log_every=1: both kinds of step reach the curve


# pretrain_vision_tower options of --vision-pretrain-steps (SimMIM, linear head, plain pixel targets)
VISION_PRETRAIN = {"batch_size": 64, "lr": 5e-3, "mask_ratio": 0.6}


def training_images(items, cfg) -> list:
    """One image per distinct training view of stage 1's split (the same split ``pretrain`` makes): views of
    held-out samples are left out, so the vision pretraining never sees an image of the retrieval eval."""
    from geovla_core.recipe.data import image_groups, split_indices

    groups = image_groups(items)
    train, held = split_indices(len(items), cfg.data.eval_size, cfg.seed,
                                groups if cfg.data.split == "image" else None)
    held_groups = {groups[i] for i in held}
    first: dict[int, int] = {}
    for i in train:
        if groups[i] not in held_groups:
            first.setdefault(groups[i], i)
    return [items[i]["image"] for i in first.values()]


def frozen_feature_probe(backbone, items, cfg, steps: int) -> dict:
    """Heads g_v, g_t alone on the FROZEN pooled features (computed once) of stage 1's training split, then
    held-out retrieval: what the tower's features allow without LoRA (the "probe" numbers above)."""
    import torch

    from geovla_core.recipe.data import collate, image_groups, split_indices
    from geovla_core.recipe.heads import ContrastiveHeads
    from geovla_core.recipe.losses import info_nce, l2_normalize, retrieval_accuracy, similarity_logits

    groups = image_groups(items)
    train, held = split_indices(len(items), cfg.data.eval_size, cfg.seed,
                                groups if cfg.data.split == "image" else None)
    backbone.eval()
    with torch.no_grad():
        V = torch.cat([backbone.pool_vision(collate(items[k:k + 128])["images"]) for k in range(0, len(items), 128)])
        T = torch.cat([backbone.pool_text([d["text"] for d in items[k:k + 128]]) for k in range(0, len(items), 128)])
    torch.manual_seed(cfg.seed)
    heads = ContrastiveHeads(V.shape[1], T.shape[1], cfg.heads, cfg.loss)
    tr = torch.tensor(train)
    sub = tr[torch.randperm(len(tr), generator=torch.Generator().manual_seed(1))[:cfg.heads.stats_samples]]
    for head, feats in ((heads.g_v, V), (heads.g_t, T)):
        if cfg.heads.standardize:
            x = feats[sub].double()
            head[0].set_stats(x.mean(0).float(), x.std(0, unbiased=False).float())
    opt = torch.optim.AdamW(heads.parameters(), lr=cfg.optim.lr, weight_decay=0.01)
    gen = torch.Generator().manual_seed(cfg.seed)

    def evaluate(idx):
        with torch.no_grad():
            logits = l2_normalize(heads.g_v(V[idx])) @ l2_normalize(heads.g_t(T[idx])).t()
        return retrieval_accuracy(logits, [items[i]["text"] for i in idx], [items[i]["category"] for i in idx])

    for step in range(1, steps + 1):
        b = tr[torch.randint(len(tr), (cfg.data.batch_size,), generator=gen)]
        logits = similarity_logits(l2_normalize(heads.g_v(V[b])), l2_normalize(heads.g_t(T[b])), heads.logit_scale())
        loss = info_nce(logits)[0]
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 100 == 0 or step == steps:
            m, t = evaluate(held), evaluate(sorted(sub[:256].tolist()))
            print(f"probe step {step}: L_con {loss.item():.2f}, held-out i2t {m['i2t_acc']:.3f} (chance "
                  f"{m['chance']:.3f}), within category {m['i2t_group_acc']:.3f} ({m['chance_group']:.3f}); "
                  f"training samples {t['i2t_acc']:.3f} / {t['i2t_group_acc']:.3f}")
    return m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="runs/pretrain_tiny")
    ap.add_argument("--scenes", type=int, default=10000, help="scenes to build from the bundled maps (cached in --work)")
    ap.add_argument("--samples", type=int, default=12000, help="Geo-QA samples drawn from them (cached in --work)")
    ap.add_argument("--workers", type=int, default=2, help="processes for building the scenes (same result for any)")
    ap.add_argument("--geoqa", default=None, help="an existing Geo-QA directory (skips building scenes and QA)")
    ap.add_argument("--synthetic", action="store_true", help="drawn road views instead of Geo-QA from maps")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch CPU threads (1 is fastest on a small shared machine: no oversubscription)")
    ap.add_argument("--vision-pretrain-steps", type=int, default=0,
                    help="masked-image pretraining of the vision tower on the TRAINING views first (0: none)")
    ap.add_argument("--vision-pretrain", default="{}",
                    help='more pretrain_vision_tower options as JSON, e.g. \'{"method": "mae", "lr": 3e-3}\'')
    ap.add_argument("--probe", type=int, default=0,
                    help="instead of stage 1: train only the heads on the frozen features for this many steps")
    ap.add_argument("overrides", nargs="*", help="config overrides, e.g. max_steps=120 optim.lr=1e-3")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    from geovla_adapter_hf import build_tiny_backbone
    from geovla_core.recipe.config import load_config
    from geovla_core.recipe.stage1 import pretrain

    work = Path(args.work)
    cfg = load_config(str(files("geovla_core") / "configs" / "pretrain_tiny.yaml"),
                      [*EXAMPLE_OVERRIDES, *args.overrides])
    t0 = time.perf_counter()
    if args.synthetic:
        from geovla_core.recipe.synthetic import make_synthetic_geoqa

        dataset, source = make_synthetic_geoqa(args.samples, seed=cfg.seed), "synthetic drawn roads"
    elif args.geoqa:
        from geovla_core.qa.dataset import GeoQADataset

        dataset, source = GeoQADataset(args.geoqa), f"Geo-QA in {args.geoqa}"
    else:
        dataset, source = geoqa_from_maps(work, args.scenes, args.samples, cfg.seed, args.workers), "Geo-QA from the bundled maps"
    items = [dataset[i] for i in range(len(dataset))]  # decode the images once
    print(f"data: {len(items)} samples ({source}), {len({d['text'] for d in items})} distinct answers, "
          f"image {items[0]['image'].shape}, {time.perf_counter() - t0:.0f} s")

    corpus = [d["question"] for d in items] + [d["answer"] for d in items]
    tiny = dict(cfg.backbone.config.get("tiny") or {})
    options = {k: v for k, v in cfg.backbone.config.items() if k in ("vision_pool", "pool_grid", "hidden_layer")}
    if args.vision_pretrain_steps:  # label-free: camera views only, never a held-out one
        vp = {**VISION_PRETRAIN, **json.loads(args.vision_pretrain), "steps": args.vision_pretrain_steps,
              "seed": cfg.seed, "images": training_images(items, cfg)}
        tiny["vision_pretrain"] = vp
    t_vp = time.perf_counter()
    backbone = build_tiny_backbone("llava", corpus=corpus, **{"seed": cfg.seed, **tiny, **options})
    report = getattr(backbone, "vision_pretrain_report", None)
    if report:
        print(f"vision pretraining: {report['steps']} steps on {report['images']} training views, masked-cell MSE "
              f"{report['first']:.3f} -> {report['last']:.3f}, {(time.perf_counter() - t_vp) / 60:.1f} min")
        tiny["vision_pretrain"] = {k: v for k, v in tiny["vision_pretrain"].items() if k != "images"}
    n_params = sum(p.numel() for p in backbone.parameters())
    print(f"backbone: tiny LLaVA {tiny} {options}, {n_params / 1e6:.2f} M parameters")
    if args.probe:
        frozen_feature_probe(backbone, items, cfg, args.probe)
        return
    torch.manual_seed(cfg.seed)
    t1 = time.perf_counter()
    result = pretrain(backbone, items, cfg, work / "stage1")
    minutes = (time.perf_counter() - t1) / 60
    b, a = result.eval_before, result.eval_after
    print(f"\nstage 1: {result.steps} steps, batch {cfg.data.batch_size}, {minutes:.1f} min on CPU, "
          f"{result.trainable_parameters} trainable parameters (LoRA + heads)")
    print(f"held-out ({cfg.data.eval_size} samples) image->text retrieval: {b['i2t_acc']:.3f} -> {a['i2t_acc']:.3f} "
          f"(chance {a['chance']:.3f}); text->image {b['t2i_acc']:.3f} -> {a['t2i_acc']:.3f}")
    for k in (5, 10):
        if f"i2t_r{k}" in a:
            print(f"  Recall@{k}: {b[f'i2t_r{k}']:.3f} -> {a[f'i2t_r{k}']:.3f} (chance {a[f'chance_r{k}']:.3f})")
    if "i2t_group_acc" in a:
        print(f"  within the sample's own category: {b['i2t_group_acc']:.3f} -> {a['i2t_group_acc']:.3f} "
              f"(chance {a['chance_group']:.3f})")
    print(f"held-out QA loss (per answer token): {b['qa_loss']:.3f} -> {a['qa_loss']:.3f}")
    steps = [r for r in result.history if "loss" in r]
    qa_steps = [r for r in steps if "l_qa" in r]
    print("train curve (step: L_con):", ", ".join(f"{r['step']}: {r['l_con']:.2f}"
                                                for r in steps[:: max(1, len(steps) // 8)]))
    print("train curve (step: L_qa):", ", ".join(f"{r['step']}: {r['l_qa']:.2f}"
                                               for r in qa_steps[:: max(1, len(qa_steps) // 8)]))
    evals = [(r["step"], r["eval"]["i2t_acc"]) for r in result.history if "eval" in r]
    if evals:
        print("held-out i2t during training:", ", ".join(f"step {s}: {v:.3f}" for s, v in evals))
    (work / "result.json").write_text(json.dumps({"source": source, "before": b, "after": a, "steps": result.steps,
                                                  "minutes": minutes, "vision_pretrain": tiny.get("vision_pretrain"),
                                                  "vision_pretrain_loss": report and [report["first"], report["last"]]},
                                                 indent=2) + "\n", encoding="utf-8")
    print(f"Phi* (merged) in {result.merged_dir}, adapter in {result.adapter_dir}")


if __name__ == "__main__":
    main()
