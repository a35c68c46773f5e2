"""``geovla quickstart [CONFIG.yaml] [key=value ...]``: the whole method on the bundled maps (CPU, minutes)."""

from __future__ import annotations

import argparse

WHAT_THE_TABLE_SHOWS = """\
What this table shows: the whole method ran end to end on the bundled maps (scenes -> Geo-QA -> stage 1 ->
stage 2 for each planner with and without Geo-VLA, identical settings -> NAVSIM v1.1 PDM score), and each
row's PDMS minus constant velocity with a 95 % interval over the scored scenes.
What it does not show: whether Geo-VLA helps. It is one training seed of a tiny random backbone with a
small stage 1; seed-to-seed changes of a few PDMS are larger than the Geo-VLA minus baseline differences
measured at this size, and the intervals above cover scenes only, not seeds. For that comparison run
`geovla reproduce table1` (3 seeds, paired intervals over scenes and seeds; see docs/experiments/)."""


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "quickstart",
        help="build scenes and Geo-QA, train both planners as baseline and Geo-VLA, print Table 1",
        description="Runs the main job on the bundled maps. Defaults: geovla_core/configs/quickstart.yaml.",
    )
    p.add_argument("config", nargs="?", help="optional YAML merged over the defaults")
    p.add_argument("overrides", nargs="*", help="OmegaConf dotlist overrides, e.g. scenes.n=800 output_dir=out")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..quickstart import load_quickstart_config, run_quickstart

    config, overrides = args.config, list(args.overrides)
    if config is not None and "=" in config:  # no YAML given, only overrides
        config, overrides = None, [config, *overrides]
    result = run_quickstart(load_quickstart_config(config, overrides))
    print()
    if result.same_map_rows:
        print(f"New scenes on the training maps (none trained on; NAVSIM's protocol), {result.same_map_scenes} "
              "scenes, NAVSIM v1.1 PDM score (percent):")
        print(result.same_map_table())
        print()
    print(f"Maps held out of training, {result.eval_scenes} scenes, NAVSIM v1.1 PDM score (percent):")
    print(result.table())
    print()
    print(WHAT_THE_TABLE_SHOWS)
    print()
    s1 = result.stage1
    print(f"Stage 1 (held-out Geo-QA): before {s1['before']}  after {s1['after']}")
    print("Timings (s): " + ", ".join(f"{k}: {v}" for k, v in result.timings.items()))
    print(f"Wrote {result.output_dir}/results.json, table.txt, per_scene/*.csv")
    for path in result.figures:
        print(f"Figure: {path}")
    return 0
