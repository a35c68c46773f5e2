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

Measured (session 4) on that 12,000-sample set, 256 samples held out BY IMAGE (no held-out view is ever
trained on), 1 torch thread on a 2-core machine, every run seeded:

    run                            i2t R@1 (chance)     R@5 (chance)   R@10 (chance)  within cat. (chance)  t2i   QA loss  min
    this script (4 epochs, 732 st.)  .012 -> .098 (.017)  .234 (.079)    .359 (.147)    .293 (.082)         .051   2.01   6.8-8
      seed=1 (other split/order)     .004 -> .051 (.015)  .160 (.072)    .242 (.136)    .238 (.075)         .039   1.66    8
      seed=2                         .000 -> .094 (.019)  .250 (.091)    .316 (.169)    .246 (.096)         .055   2.02    7
    epochs=6                         .012 -> .094 (.017)  .293 (.079)    .418 (.147)    .328 (.082)         .066   1.61   10.1
      epochs=6 seed=1                .004 -> .059 (.015)  .207 (.072)    .270 (.136)    .227 (.075)         .023   1.33    9.7
    loss.qa_every=2 (4 epochs)       .012 -> .086 (.017)       -              -         .309 (.082)         .082   1.15   10.6
    loss.qa_every=2 epochs=2         .012 -> .070 (.017)       -              -         .207 (.082)         .102   1.83    5
    2x the data (20,000 scenes, 24,000 samples, 14,907 views; 2 runs beside each other, times inflated):
      epochs=2 (740 steps)           .012 -> .090 (.018)  .184 (.084)    .301 (.157)    .230 (.090)         .039   1.70    9.0
      epochs=4 (1480 steps)          .012 -> .109 (.018)  .258 (.084)    .371 (.157)    .320 (.090)         .062   1.22   17.4

(A from-scratch run of this script as committed, data built by it, gave the first row exactly: 13.5 min in
all, 6.5 of them building the data. R@5/R@10 were added after the qa_every=2 rows ran. ``seed`` changes the held-out draw, the heads, LoRA
and the data order; the tiny tower's own ``seed`` stays that of ``backbone.config.tiny``.)

What this shows. Retrieval of the exact answer text rises from below chance to 3.4-5.8x chance at
Recall@1 over three seeds (.051-.098 against .015-.019; 4.7 to 10 binomial standard deviations of a
random ranking above chance), 2.2-3.7x at Recall@5 and 2.6-4.0x within the sample's own category; the QA
loss falls 7.1 -> 1.3-2.0 nats. Twice the data at the same number of steps gives the same; twice the data
and steps, 6.1x (.109). The previous default (3,000 samples, 1,667 views; the
table below) gave 2-4x at Recall@1 and 2.3-3.1x within category: 4.5x the camera views did more than any
change to the recipe tried before. Two ceilings put these numbers in proportion. (1) The image cannot
know which of its questions was asked, so an oracle image embedding that knows every answer of its view
scores at most ~.45 overall (measured on the earlier 3,000-sample split), 1.0 within category. (2) Answers state numbers to 0.1 m or
1 degree (750-1,755 distinct texts), and examples/retrieval_decomposition.py shows the image side is
what limits: with a perfect image side (the record's ``truth``) the tiny random text path alone retrieves
.65 within category, while with a perfect text side heads on pixels or on the frozen tower reach only
.27-.29 (2000 steps, these 7,454 views), and training the whole tower against the truth side gave .28;
the full stage-1 run's .23-.33 within category sits at that ceiling. So with a from-scratch tiny
tower, how much metric road geometry a few thousand 64x128 rendered views teach is the limit; a vendor
pretrained tower (the adapters load any from a local path) is what the paper's backbones bring.

Earlier measurements, on the previous default data (kept for the record):

Measured with ``--geoqa`` of ``geovla qa build --n 3000 --kind static --seed 0`` on 2000 map scenes (3000
samples, 1667 images, 750 distinct answers), 1 torch thread on a 2-core machine shared with other runs
(times are inflated by that), 256 held-out samples; every run seeded (a rerun gives the same numbers).
The held-out set is now split BY IMAGE (``data.split=image``: no held-out view is ever trained on; the
old per-sample split let a held-out image be trained with its other questions); chance is computed
as before (mean fraction of gallery texts equal to the query's):

    run (all: grid 4x4 Pool, batch 64, split by image)        i2t (chance .021)  within cat. (.099)  QA loss  min
    A  previous settings (4 epochs, QA every step)               .004 -> .043       .043 -> .168       2.16    4.3
    C  A + heads.standardize                                      .004 -> .070       .043 -> .168       2.28    4.6
    D  C + loss.qa_every=2, 6 epochs (same time, 252 steps)       .004 -> .043       .043 -> .184       2.39    4.8
    E  D + LoRA on the patch-embedding conv  (= previous default)    .008 -> .039       .043 -> .230       2.52    4.4
    E, seed=1 (another held-out draw: chance .015 / .074)         .004 -> .062       .039 -> .227       2.44    6.2
    E  split by sample instead (chance .019 / .091)               .008 -> .031       .039 -> .160       2.36    6.7
    E  on 6000 samples / 4044 images, 3 epochs (chance .019/.094) .008 -> .047       .027 -> .156       1.96    5.9
    (E rerun from the script as then committed: the same numbers; 4.4 min, 5.8 in its first run beside other jobs.)
    Tried, no better: contrastive warm-up of 40 steps (.047/.203, QA 2.89); no image twice in a batch
    (data.unique_images: .039/.172); LoRA lr 7e-4 with heads at 2e-3 (.035/.191, QA 3.79); the vision
    tower's LoRA alone at 5e-4 (optim.lr_by_prefix: .039/.199, QA 2.49); heads at 5e-3 (slower L_con,
    stopped); heads at 1e-2 without standardize (collapse: L_con stuck at ln 64).
    Diagnostic only (not the paper's recipe): no LoRA in the vision tower, .062 / .246, QA 2.81.

What this shows. The QA loss falls (7.1 -> ~2.5) and retrieval within the sample's category rises to
2.3-3.1x chance (.230 vs .099; seed 1 .227 vs .074), but overall image-to-text retrieval stays at 2-4x
chance (.039 vs .021; seed 1 .062 vs .015), NOT the 5x aimed for, and differences between these runs of a
few hundredths are noise (256 queries: one query is .004; a binomial sd at .05 is .014, at .2 it is .025).
heads.standardize has a mechanism and a probe behind it (the random tower's pooled features have a mean
pairwise cosine of 0.90, so every image starts at nearly one embedding; centring them takes a heads-only
probe from L_con 3.65 to 3.14 in 168 steps and within-category .148 -> .199, and held-out text->image .008
-> .070 in the full run); the other rows are within noise of each other (the conv LoRA's .230 vs .184 is
about 1.3 sd). Bounds: an oracle image embedding that knows every answer of its image scores .45 overall on
this split (.70 split by sample; several held-out samples of one image share one embedding and so at most
one of them can be right), 1.0 within category; heads trained on the frozen features alone (probe, 168-1000
steps) reach .04-.06 overall and .18-.22 within category for every pool, temperature, head width and
learning rate tried, and batches without a repeated answer text do not change that. The full runs (.17-.25
within category) land where those frozen-feature heads do, so the tiny random vision tower is the limit, not
the optimiser: in a few hundred steps LoRA does not learn metric road geometry from ~1400 training images
(4044 did not help at the same step budget either), and the answers are fine-grained (750 distinct texts,
many differing in one number).

Label-free vision-tower pretraining (``--vision-pretrain-steps N``, off by default because it does not
help): before stage 1 the tower is trained by masked image modelling on the camera views of the training
samples only (1545 views; never a held-out one), no labels, no Geo-QA text
(:mod:`geovla_adapter_hf.vision_pretrain`; defaults here SimMIM, linear head, batch 64, lr 5e-3, 60 %
of the 8x8 patches masked). Same data, split and seed as above, the E rows rerun beside it:

    run                                                         i2t (chance .021)  within cat. (.099)  QA loss  min
    E  (rerun, same code and machine)                              .008 -> .039       .043 -> .230       2.52    3.9
    E + SimMIM 1200 steps (+2.2 min; masked-patch MSE .161 -> .045) .000 -> .059       .016 -> .211       2.51    4.2
    same, no LoRA in the (pretrained) tower (diagnostic)           .008 -> .062       .094 -> .258       3.12    3.2

Heads trained on the frozen grid-pooled features alone (``--probe 600``: 600 steps, batch 64; 300 in brackets): random
tower .051 / .219 (.066 / .207); SimMIM 1200 steps as above .086 / .273 (.078 / .227), but with seed=1
(another tower and split, chance .015 / .074) random .078 / .195 and SimMIM .066 / .191, so no gain
beyond noise. No better either (300-600 probe steps, seed 0): SimMIM 600 steps at lr 1e-3 (.047 / .168),
per-patch normalised targets (.039 / .164), 75 % masked for 1500 steps (.051 / .199), 1-2 transformer
decoder layers (.043-.066 / .203-.207), targets minus the mean image (.059-.062 / .199-.223), 2000 steps
at lr 3e-3 (.070 / .246, 3.5 min), MAE with the encoder on the visible 25 % only (1500 steps, .059 / .234).
Why: the views share one layout (sky above grass and road), which the mean image alone predicts to a
normalised MSE of .078 (of a variance of .67), so the reconstruction is mostly that prior (the best runs
reach .040-.045); and even the raw pixels, 16x16 or 32x32, give such heads only .043 / .16-.18, while the
probes overfit (training-set retrieval .2-.4 overall, .4-.66 within category, at 600-1000 steps). What
limits retrieval here is ~1500 training views for 750 fine-grained answers, not features a generic
pretraining of the tower could supply. Commands (``--geoqa`` the 3000-sample set above, 1 thread):
``--vision-pretrain-steps 1200`` (the diagnostic adds ``lora.vision=false "lora.extra_targets=[]"``);
``--probe 600`` with or without it, ``seed=1`` for the second seed; the other variants through
``--vision-pretrain '{"method": "mae", "decoder_layers": 1, "mask_ratio": 0.75, ...}'``.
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
