"""``geovla evaluate (--scenes PATH | --metric-cache DIR) --predictions FILE [--scorer pdms] [--csv out.csv]``.

Scores predictions (JSON/JSONL keyed by scene token, see ``docs/predictions-format.md``) on scoring scenes
(a ``navsim-ref-scene/1`` JSONL file, or a scene dataset directory) and prints the paper's table: NC, DAC,
TTC, C, EP in percent (two decimals) and PDMS (one decimal), with every invalid scene and its reason.
``--human`` scores the scenes' logged expert trajectories instead of a predictions file. ``--metric-cache``
and foreign predictions files (a NAVSIM submission pickle) are read by scoring-format plugins
(:mod:`geovla_core.scoring.formats`).

A scene without a prediction, or whose prediction cannot be scored, is invalid. By default any invalid
scene makes the command exit with status 3 after printing the table (the PDMS over the valid scenes,
NAVSIM's own report, beside the PDMS over all scenes with the invalid ones scored 0), so a partial
predictions file can never pass for a better score; ``--allow-invalid`` accepts invalid scenes (exit 0).
``--json`` prints ``null`` for a mean that is undefined (no valid scene).
"""

from __future__ import annotations

import argparse
import sys

INVALID_EXIT = 3  # distinct from 1 (a user error): the scores were computed, but not for every scene


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("evaluate", help="score predictions with the PDM score (NAVSIM v1.1) or open-loop L2")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--scenes", help="scoring scenes: .jsonl(.gz) file or scene dataset directory")
    where.add_argument("--metric-cache", help="a foreign scene cache read by a plugin, e.g. a NAVSIM v1.1 metric "
                       "cache folder (pip install geovla-adapter-navsim)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--predictions", help="predictions file (.json or .jsonl) keyed by scene token, or a "
                     "foreign one a plugin reads (a NAVSIM submission .pkl)")
    src.add_argument("--human", action="store_true", help="score the scenes' logged expert trajectories")
    p.add_argument("--scorer", default="pdms", help="registered scorer name (default: pdms; also: openloop)")
    p.add_argument("--csv", help="write per-scene results to this CSV file")
    p.add_argument("--workers", type=int, default=1, help="processes for scoring (default 1)")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="where chunks of scenes are scored: local processes (default) or a Ray cluster "
                   "(pip install \"geovla-core[ray]\"; RAY_ADDRESS picks the cluster, else a local instance)")
    p.add_argument("--cache-dir", help="on-disk cache of the agent-independent work, one per dataset")
    p.add_argument("--json", action="store_true", help="print the summary as JSON instead of the table "
                   "(undefined means are null)")
    p.add_argument("--allow-invalid", action="store_true",
                   help="exit 0 even when scenes are missing or invalid (the default exits with status 3)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..plugins import get_registry
    from ..scoring import ScoringError, load_scenes
    from ..scoring.formats import load_any_predictions, load_metric_cache
    from ..scoring.from_scene import human_predictions

    factory = get_registry("scorer").get(args.scorer)
    scenes = load_metric_cache(args.metric_cache, workers=args.workers) if args.metric_cache else load_scenes(args.scenes)
    if not scenes:
        raise ScoringError(f"{args.scenes}: no scenes")
    if args.human and args.metric_cache and all(s.expert_trajectory is None for s in scenes):
        raise ScoringError(f"{args.metric_cache}: a metric cache holds no logged expert trajectory, so --human has "
                           f"nothing to score; give --predictions (e.g. a NAVSIM submission.pkl)")
    predictions = human_predictions(scenes) if args.human else load_any_predictions(args.predictions)
    options = {"executor": args.executor} if args.executor != "local" else {}
    scorer = factory(workers=args.workers, cache_dir=args.cache_dir, progress=len(scenes) > 50, **options)
    try:
        result = scorer.score(scenes, predictions)
    finally:
        getattr(scorer, "close", lambda: None)()
    from ..jsonout import dumps

    summary = result.summary()
    if args.json:
        print(dumps(summary, indent=2))
    else:
        print(result.table())
    if args.csv:
        result.to_csv(args.csv)
        print(f"per-scene results: {args.csv}", file=sys.stderr if args.json else sys.stdout)
    bad = summary["n_invalid"]
    if bad and not args.allow_invalid:
        print(f"geovla evaluate: error: {bad} of {summary['n_scenes']} scenes are missing or invalid "
              f"(listed above); they are left out of the valid-scene means, which a partial predictions file "
              f"would otherwise improve. Pass --allow-invalid to accept them.", file=sys.stderr)
        return INVALID_EXIT
    return 0
