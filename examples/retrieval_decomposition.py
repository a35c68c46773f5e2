"""Which side limits held-out Geo-QA retrieval at toy scale, the image or the text?

    python examples/retrieval_decomposition.py GEOQA_DIR [--steps 600] [--pairs truth:truth,pixels:text,...]

Trains only the projection heads g_v, g_t (InfoNCE, batch 64, the held-out split of
examples/pretrain_tiny.py: 256 samples by image) on fixed features of each side and reports held-out
image-to-text retrieval, overall and within the sample's category. Image side: ``pixels`` (the view
average-pooled to 16x32), ``tower`` (the tiny random CLIP tower, 4x4 grid pool) or ``truth``; text side:
``text`` (the tiny random Llama's pooled answer) or ``truth``. ``truth`` is the record's own ``truth``
dict (numbers standardised per category and field, everything else one-hot, plus the category): an
oracle that knows exactly what the answer states.

What it measured (the tiny random text path retrieves .62-.65 against a perfect image side; images reach
only ~.23-.29 against a perfect text side): docs/experiments/2026-12-14-retrieval-decomposition.md.
"""

from __future__ import annotations

import argparse
import json
from importlib.resources import files
from pathlib import Path


def truth_features(items: list[dict], records: dict[str, dict]):
    """One row per sample: its category one-hot, its numeric truth fields standardised per (category, field),
    and its other truth fields one-hot per (category, field, value)."""
    import numpy as np
    import torch

    truth = [records[d["id"]].get("truth") or {} for d in items]
    cats = sorted({d["category"] for d in items})
    values: dict[tuple[str, str], list] = {}
    for d, t in zip(items, truth):
        for k, v in t.items():
            values.setdefault((d["category"], k), []).append(v)
    numeric = {ck: (float(np.mean(v)), float(np.std(v)) + 1e-6) for ck, v in values.items()
               if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)}
    columns = [("cat", c) for c in cats] + [("num", ck) for ck in numeric]
    columns += [("val", ck, j) for ck, v in values.items() if ck not in numeric for j in sorted({json.dumps(x) for x in v})]
    col = {c: i for i, c in enumerate(columns)}
    out = np.zeros((len(items), len(columns)), np.float32)
    for i, (d, t) in enumerate(zip(items, truth)):
        out[i, col[("cat", d["category"])]] = 1.0
        for k, v in t.items():
            ck = (d["category"], k)
            if ck in numeric:
                out[i, col[("num", ck)]] = (v - numeric[ck][0]) / numeric[ck][1]
            else:
                out[i, col[("val", ck, json.dumps(v))]] = 1.0
    return torch.from_numpy(out)


def heads_only_retrieval(image_feats, text_feats, items, train, held, cfg, steps: int) -> dict:
    """Standardised MLP heads trained with symmetric InfoNCE on fixed features; held-out retrieval."""
    import torch

    from geovla_core.recipe.heads import ContrastiveHeads
    from geovla_core.recipe.losses import info_nce, l2_normalize, retrieval_accuracy, similarity_logits

    torch.manual_seed(cfg.seed)
    heads = ContrastiveHeads(image_feats.shape[1], text_feats.shape[1], cfg.heads, cfg.loss)
    tr = torch.tensor(train)
    for head, feats in ((heads.g_v, image_feats), (heads.g_t, text_feats)):
        x = feats[tr].double()
        head[0].set_stats(x.mean(0).float(), x.std(0, unbiased=False).float())
    opt = torch.optim.AdamW(heads.parameters(), lr=cfg.optim.lr, weight_decay=0.01)
    gen = torch.Generator().manual_seed(cfg.seed)
    for _ in range(steps):
        b = tr[torch.randint(len(tr), (cfg.data.batch_size,), generator=gen)]
        z_i, z_t = l2_normalize(heads.g_v(image_feats[b])), l2_normalize(heads.g_t(text_feats[b]))
        loss = info_nce(similarity_logits(z_i, z_t, heads.logit_scale()))[0]
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        logits = l2_normalize(heads.g_v(image_feats[held])) @ l2_normalize(heads.g_t(text_feats[held])).t()
    return retrieval_accuracy(logits, [items[i]["text"] for i in held], [items[i]["category"] for i in held])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("geoqa", help="a Geo-QA directory (geo_qa.jsonl with truth fields)")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--pairs", default="truth:truth,truth:text,pixels:truth,tower:truth,pixels:text,tower:text")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    from geovla_adapter_hf import build_tiny_backbone
    from geovla_core.qa.dataset import GeoQADataset
    from geovla_core.recipe.config import load_config
    from geovla_core.recipe.data import collate, image_groups, split_indices

    pairs = [tuple(p.split(":")) for p in args.pairs.split(",")]
    for image_side, text_side in pairs:
        if image_side not in ("pixels", "tower", "truth") or text_side not in ("text", "truth"):
            raise SystemExit(f"--pairs: {image_side}:{text_side} is not image(pixels|tower|truth):text(text|truth)")
    cfg = load_config(str(files("geovla_core") / "configs" / "pretrain_tiny.yaml"),
                      ["data.eval_size=256", "data.batch_size=64", "data.split=image", "heads.standardize=true"])
    dataset = GeoQADataset(args.geoqa)
    items = [dataset[i] for i in range(len(dataset))]
    with (Path(args.geoqa) / "geo_qa.jsonl").open(encoding="utf-8") as f:
        records = {r["id"]: r for r in map(json.loads, f)}
    train, held = split_indices(len(items), cfg.data.eval_size, cfg.seed, image_groups(items))

    feats = {"truth": truth_features(items, records)}
    images = torch.cat([collate(items[k:k + 256])["images"] for k in range(0, len(items), 256)])
    feats["pixels"] = torch.nn.functional.adaptive_avg_pool2d(images.float(), (16, 32)).flatten(1)
    tiny = dict(cfg.backbone.config["tiny"])
    backbone = build_tiny_backbone("llava", corpus=[d["question"] for d in items] + [d["answer"] for d in items],
                                   **tiny, vision_pool="grid", pool_grid=4).eval()
    with torch.no_grad():
        feats["tower"] = torch.cat([backbone.pool_vision(images[k:k + 128]) for k in range(0, len(items), 128)])
        feats["text"] = torch.cat([backbone.pool_text([d["text"] for d in items[k:k + 128]])
                                   for k in range(0, len(items), 128)])
    print(f"{len(items)} samples, {len(set(image_groups(items)))} images; {args.steps} head steps per pair")
    for image_side, text_side in pairs:
        m = heads_only_retrieval(feats[image_side], feats[text_side], items, train, held, cfg, args.steps)
        print(f"{image_side:>6} | {text_side:<5}  i2t {m['i2t_acc']:.3f} (chance {m['chance']:.3f})  "
              f"within category {m['i2t_group_acc']:.3f} (chance {m['chance_group']:.3f})", flush=True)


if __name__ == "__main__":
    main()
