"""Entry point of the ``geovla`` console script.

Each name in :data:`COMMANDS` is a module ``geovla_core.cli.<name>`` with ``register(subparsers)``,
which adds its parser and sets ``func(args) -> int``. Modules are imported when the parser is built,
so a subcommand's heavy imports belong inside its ``func``.

:func:`main` is the one error boundary of every subcommand: a :class:`~geovla_core.errors.GeovlaError`
or an operating-system error (missing file, permission denied, disk full) is printed as one line
``geovla CMD: error: ...`` (exit 1); Ctrl-C exits 130; a closed pipe (``geovla map info F | head -1``)
ends quietly (exit 141, as after SIGPIPE). Anything else is a bug in geovla and keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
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
    "rl",
    "plan",
    "evaluate",
    "quickstart",
    "reproduce",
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
    _one_line_warnings()
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, inside the boundary, not at interpreter exit
        return code
    except BrokenPipeError:
        _silence_stdout()
        return 141
    except GeovlaError as exc:
        print(f"geovla {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"geovla {args.command}: error: {_os_message(exc)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"geovla {args.command}: interrupted", file=sys.stderr)
        return 130


def _one_line_warnings() -> None:
    """geovla's own warnings (a repaired map element, a resume fallback) print as ``geovla: warning: ...``."""
    import warnings

    from ..errors import GeovlaWarning

    default = warnings.showwarning
    if getattr(default, "_geovla", False):
        return

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, GeovlaWarning):
            print(f"geovla: warning: {message}", file=file or sys.stderr)
        else:
            default(message, category, filename, lineno, file, line)

    show._geovla = True  # type: ignore[attr-defined]
    warnings.showwarning = show


def _os_message(exc: OSError) -> str:
    where = f"{exc.filename}: " if exc.filename else ""
    return f"{where}{exc.strerror or exc}"


def _silence_stdout() -> None:
    """After EPIPE, point stdout at /dev/null so Python's final flush cannot raise again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
