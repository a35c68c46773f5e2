"""``geovla qa build|stats|probe``: build a Geo-QA dataset from planning scenes, summarise it, and score
model answers against its map truth."""

from __future__ import annotations

import argparse
import json


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("qa", help="Geo-QA: build, summarise and probe map-grounded QA datasets")
    sub = p.add_subparsers(dest="qa_command", metavar="ACTION", required=True)

    b = sub.add_parser("build", help="sample a category-balanced Geo-QA dataset from a scene dataset")
    b.add_argument("--scenes", required=True, help="planning-scene dataset directory (geovla scenes build)")
    b.add_argument("--out", required=True, help="output directory (geo_qa.jsonl + map_qa_images/)")
    b.add_argument("--n", type=int, default=3000, help="number of samples, split evenly over categories (3000)")
    b.add_argument("--kind", choices=("static", "dynamic"), default="static",
                   help="static road-structure QA (the paper's Geo-QA) or the dynamic-object variant")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--split", default="train", help="scene split to use: train (default), holdout or all")
    b.add_argument("--generators", default=None,
                   help="comma-separated registered generator names (default: all of --kind)")
    b.add_argument("--limit-scenes", type=int, default=None, help="use only the first N scenes")
    b.add_argument("--overwrite", action="store_true", help="replace an existing Geo-QA dataset in --out")
    b.add_argument("--workers", type=_workers, default="auto",
                   help="worker processes for the per-scene work: a number, or auto (default: one per CPU, at most "
                        "one per 256 scenes; the dataset does not depend on it)")
    b.add_argument("--executor", choices=("local", "ray"), default="local",
                   help='run the per-scene work on local processes (default) or a Ray cluster (pip install '
                        '"geovla-core[ray]"; RAY_ADDRESS picks the cluster, else a local instance); the dataset '
                        'is the same')
    b.set_defaults(func=run_build)

    s = sub.add_parser("stats", help="counts per category, answer length, distinct questions")
    s.add_argument("dataset", help="Geo-QA directory or JSONL file")
    s.add_argument("--json", action="store_true", help="print machine-readable JSON")
    s.set_defaults(func=run_stats)

    q = sub.add_parser("probe", help="score free-text answers against the dataset's map truth (0-100)")
    q.add_argument("dataset", help="Geo-QA directory or JSONL file")
    q.add_argument("--answers", required=True,
                   help='JSONL of {"id", "answer"} (or Geo-QA records), or one JSON object id -> answer')
    q.add_argument("--json", action="store_true", help="print machine-readable JSON")
    q.set_defaults(func=run_probe)


def _workers(value: str) -> int | str:
    if value == "auto":
        return value
    try:
        return int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'auto', got {value!r}") from None


def run_build(args: argparse.Namespace) -> int:
    from pathlib import Path

    from tqdm import tqdm

    from ..atomic import prepare_target
    from ..errors import ConfigError
    from ..qa.build import OWNED, build_from_scene_dataset

    if args.n <= 0:
        raise ConfigError(f"--n must be positive, got {args.n}")
    if args.workers != "auto" and args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    prepare_target(Path(args.out), overwrite=args.overwrite, owned=OWNED, what="Geo-QA dataset")  # fail fast
    split = None if args.split == "all" else args.split
    names = [n.strip() for n in args.generators.split(",") if n.strip()] if args.generators else None
    result = build_from_scene_dataset(args.scenes, args.out, args.n, split=split, limit=args.limit_scenes,
                                      kind=args.kind, seed=args.seed, generators=names, executor=args.executor,
                                      workers=args.workers, progress=tqdm, overwrite=args.overwrite)
    counts = ", ".join(f"{c} {k}" for c, k in result.counts.items())
    on = f" ({result.workers} workers)" if result.workers > 1 else ""
    print(f"wrote {sum(result.counts.values())} {args.kind} Geo-QA records ({counts}) and {result.images} images to "
          f"{result.out}{on}")
    return 0


def run_stats(args: argparse.Namespace) -> int:
    from ..qa.records import read_records
    from ..qa.stats import dataset_stats

    stats = dataset_stats(read_records(args.dataset))
    print(json.dumps(stats.to_dict(), indent=2) if args.json else stats.table())
    return 0


def run_probe(args: argparse.Namespace) -> int:
    from ..qa.probe import probe, read_answers
    from ..qa.records import read_records

    result = probe(read_records(args.dataset, check_images=False), read_answers(args.answers))
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
        return 0
    for cat, score in result.per_category.items():
        print(f"{cat:<14}{score:7.2f}   ({result.counts[cat]} samples)")
    for label, value in (("static", result.static), ("dynamic", result.dynamic)):
        if value is not None:
            print(f"{label + ' avg':<14}{value:7.2f}")
    print(f"{'overall':<14}{result.overall:7.2f}")
    if result.missing_answers:
        print(f"{result.missing_answers} record(s) had no answer and scored 0")
    return 0
