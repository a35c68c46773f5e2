"""``geovla reproduce table1|table2|table3|probe|all [CONFIG.yaml] [key=value ...]``: the paper's tables
under the fixed protocol of ``geovla_core/configs/reproduce.yaml``; rerun the same command to resume."""

from __future__ import annotations

import argparse

CHOICES = ("table1", "table2", "table3", "probe", "all")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "reproduce",
        help="the paper's Tables 1-3 and QA probe under a fixed protocol (>= 3 seeds, both held-out sets); resumable",
        description="Runs (or resumes) every run the chosen table needs and writes tables.md, results.json and "
                    "figures/ to output_dir. Defaults: geovla_core/configs/reproduce.yaml.",
    )
    p.add_argument("table", choices=CHOICES, help="which table (all: every table and the probe)")
    p.add_argument("config", nargs="?", help="optional YAML merged over the protocol")
    p.add_argument("overrides", nargs="*", help="OmegaConf dotlist overrides, e.g. seeds=[0,1,2] output_dir=out")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..reproduce import load_protocol, reproduce

    config, overrides = args.config, list(args.overrides)
    if config is not None and "=" in config:
        config, overrides = None, [config, *overrides]
    result = reproduce(load_protocol(config, overrides), args.table)
    print()
    print(result.markdown)
    print(f"Wrote {result.output_dir}/tables.md, results.json, protocol.yaml, runs/*.json")
    for path in result.figures:
        print(f"Figure: {path}")
    return 0
