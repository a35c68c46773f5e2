"""``geovla scenes build|show``: build a scene dataset from maps; draw one scene."""

from __future__ import annotations

import argparse
import time


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("scenes", help="build planning scenes on maps, or show one")
    sub = p.add_subparsers(dest="scenes_command", metavar="ACTION", required=True)

    b = sub.add_parser("build", help="build a scene dataset (front images + scenes.jsonl + manifest.json)")
    b.add_argument("--maps", nargs="+", metavar="PATH",
                   help="map files or folders (default: the bundled maps); with --source: the dataset's map root")
    b.add_argument("--out", required=True, help="output dataset directory")
    b.add_argument("--n", type=int, default=None,
                   help="number of scenes (default 2000; with --source: at most this many, default all)")
    b.add_argument("--source", metavar="NAME",
                   help="read recorded scenes with this registered scene source (e.g. navsim) instead of generating them")
    b.add_argument("--data", metavar="DIR", help="with --source: the dataset root (NAVSIM: OPENSCENE_DATA_ROOT)")
    b.add_argument("--split", metavar="NAME", help="with --source: the split folder (NAVSIM: e.g. trainval, test, mini)")
    b.add_argument("--tokens", metavar="FILE",
                   help="with --source: a scene filter the source reads (NAVSIM: a token list, one a line, or "
                        "NAVSIM's scene-filter YAML such as navtrain.yaml)")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--holdout", nargs="*", default=[], metavar="MAP",
                   help="maps (name, file name or stem) whose scenes get split 'holdout' instead of 'train'; "
                        "with --source: split names (e.g. test) whose scenes are held out")
    b.add_argument("--workers", type=int, default=1, help="worker processes (the result does not depend on it)")
    b.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="run the build on local processes (default) or a Ray cluster (pip install \"geovla-core[ray]\"; "
                   "RAY_ADDRESS picks the cluster, else a local instance); the dataset is the same")
    b.add_argument("--no-logged", action="store_true", help="only generated scenes")
    b.add_argument("--size", default="64x128", metavar="HxW", help="image size (default 64x128)")
    b.add_argument("--overwrite", action="store_true", help="replace an existing dataset in --out")
    b.set_defaults(func=run_build)

    s = sub.add_parser("show", help="draw a scene's front image beside a bird's-eye view")
    s.add_argument("dataset", help="dataset directory")
    s.add_argument("--index", type=int, default=0)
    s.add_argument("-o", "--output", default="scene.png")
    s.set_defaults(func=run_show)


def _map_files(paths: list[str] | None):
    from pathlib import Path

    from ..errors import MapError
    from ..scenes.build import MAP_SUFFIXES, bundled_map_files

    if not paths:
        return bundled_map_files()
    out = []
    for p in map(Path, paths):
        if p.is_dir():
            out += sorted(q for q in p.rglob("*") if q.suffix.lower() in MAP_SUFFIXES)
        elif p.is_file():
            out.append(p)
        else:
            raise MapError(f"{p}: no such map file or folder")
    if not out:
        raise MapError(f"no map files ({', '.join(MAP_SUFFIXES)}) in {', '.join(paths)}")
    return out


def _run_source_build(args: argparse.Namespace) -> int:
    from pathlib import Path

    from tqdm import tqdm

    from ..errors import DatasetError
    from ..scenes.sources import build_from_source

    if not args.data or not args.split:
        raise DatasetError("--source needs --data DIR and --split NAME")
    if args.maps and len(args.maps) != 1:
        raise DatasetError("with --source, --maps takes one map root folder")
    options = {"holdout": args.split in args.holdout}
    if args.n is not None and args.n < 1:
        raise DatasetError(f"--n must be at least 1, got {args.n}")
    if args.n is not None:
        options["limit"] = args.n
    if args.tokens:
        if not Path(args.tokens).is_file():
            raise DatasetError(f"{args.tokens}: no such scene filter / token list")
        options["scene_filter"] = args.tokens
    t0 = time.perf_counter()
    with tqdm(total=args.n, unit="scene", desc="scenes") as bar:
        manifest = build_from_source(args.source, args.out, data=args.data, split=args.split,
                                     maps=args.maps[0] if args.maps else None, overwrite=args.overwrite,
                                     progress=bar.update, **options)
    dt = time.perf_counter() - t0
    c = manifest["counts"]
    print(f"wrote {manifest['num_scenes']} {args.source} scenes to {args.out} in {dt:.1f} s")
    print(f"  command: {c['command']}\n  scenario: {c['scenario']}\n  split: {c['split']}")
    return 0


def run_build(args: argparse.Namespace) -> int:
    if args.source:
        return _run_source_build(args)
    from tqdm import tqdm

    from ..errors import ValidationError
    from ..scenes.build import BuildConfig, build_dataset
    from ..scenes.camera import CameraConfig

    try:
        h, w = (int(x) for x in args.size.lower().split("x"))
    except ValueError:
        raise ValidationError(f"--size must look like 64x128, got {args.size!r}") from None
    if args.workers < 1:
        raise ValidationError(f"--workers must be at least 1, got {args.workers}")
    if args.n is None:
        args.n = 2000
    cfg = BuildConfig(maps=_map_files(args.maps), n=args.n, seed=args.seed, holdout=list(args.holdout),
                      camera=CameraConfig(height=h, width=w), include_logged=not args.no_logged,
                      workers=args.workers, executor=args.executor)
    t0 = time.perf_counter()
    with tqdm(total=args.n, unit="scene", desc="scenes") as bar:
        manifest = build_dataset(cfg, args.out, overwrite=args.overwrite, progress=bar.update)
    dt = time.perf_counter() - t0
    c = manifest["counts"]
    print(f"wrote {manifest['num_scenes']} scenes to {args.out} in {dt:.1f} s ({manifest['num_scenes'] / dt:.1f} scenes/s)")
    print(f"  kind: {c['kind']}\n  command: {c['command']}\n  scenario: {c['scenario']}\n  split: {c['split']}")
    if manifest["num_scenes"] < args.n:
        print(f"  note: {args.n - manifest['num_scenes']} requested scenes could not be generated")
    return 0


def run_show(args: argparse.Namespace) -> int:
    from ..atomic import IMAGE_SUFFIXES, check_output_file
    from ..scenes.bev import draw_scene
    from ..scenes.dataset import SceneDataset

    check_output_file(args.output, IMAGE_SUFFIXES, "image")

    ds = SceneDataset(args.dataset)
    if not 0 <= args.index < len(ds):
        from ..errors import DatasetError

        raise DatasetError(f"{args.dataset}: index {args.index} out of range (0..{len(ds) - 1})")
    out = draw_scene(ds.scene(args.index), args.output)
    print(f"wrote {out}")
    return 0
