"""Entry point of the ``geovla`` console script.

Each name in :data:`COMMANDS` is a module ``geovla_core.cli.<name>`` with ``register(subparsers)``,
which adds its parser and sets ``func(args) -> int``. Modules are imported when the parser is built,
so a subcommand's heavy imports belong inside its ``func``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

from ..errors import GeovlaError
from ..version import API_VERSION, __version__

COMMANDS: tuple[str, ...] = (
    "plugins",
    "map",
    "qa",
    "scenes",
    "pretrain",
    "finetune",
    "plan",
    "evaluate",
    "quickstart",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="geovla",
        description="Geometry-aware pretraining for vision-language-action driving planners.",
    )
    parser.add_argument("--version", action="version", version=f"geovla {__version__} (plugin API {API_VERSION})")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"{__package__}.{name.replace('-', '_')}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except GeovlaError as exc:
        print(f"geovla {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"geovla {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
