"""``geovla-navsim``: NAVSIM-side helpers (the scoring itself is ``geovla evaluate --metric-cache``).

    geovla-navsim submission PREDICTIONS -o submission.pkl --team-name T --authors A B --email E \
        --institution I --country C       # geovla predictions (.json/.jsonl) -> NAVSIM submission pickle
    geovla-navsim searchpath              # the Hydra search path that makes `agent=geovla` selectable
    geovla-navsim sample-data             # the folder of the bundled NAVSIM v1.1 metric caches (source checkout)
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from geovla_core import GeovlaError

NAVSIM_COMMON_CONFIG = "pkg://navsim.planning.script.config.common"
AGENT_CONFIG = "pkg://geovla_adapter_navsim.config"


def _submission(args: argparse.Namespace) -> int:
    from geovla_core.scoring.formats import load_any_predictions

    from .submission import write_submission

    predictions = load_any_predictions(args.predictions)
    out = write_submission(predictions, args.output, team_name=args.team_name, authors=args.authors,
                           email=args.email, institution=args.institution, country=args.country)
    print(f"{out}: NAVSIM submission with {len(predictions)} trajectories")
    return 0


def _searchpath(args: argparse.Namespace) -> int:
    print(f"hydra.searchpath=[{NAVSIM_COMMON_CONFIG},{AGENT_CONFIG}]")
    return 0


def _sample_data(args: argparse.Namespace) -> int:
    from pathlib import Path

    data = Path(__file__).resolve().parents[1] / "tests" / "data" / "navsim-metric-cache"
    if not (data / "metric_cache").is_dir():
        raise GeovlaError(f"{data}: the sample metric caches ship with a source checkout of geovla "
                          f"(adapters/geovla-adapter-navsim/tests/data), not with an installed wheel")
    print(data)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="geovla-navsim", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("submission", help="write a NAVSIM v1.1 submission pickle from geovla predictions")
    s.add_argument("predictions", help="geovla predictions (.json / .jsonl, see docs/predictions-format.md)")
    s.add_argument("-o", "--output", required=True, help="the submission .pkl to write")
    s.add_argument("--team-name", default="geovla")
    s.add_argument("--authors", nargs="+", default=["geovla"])
    s.add_argument("--email", default="")
    s.add_argument("--institution", default="")
    s.add_argument("--country", default="", help="NAVSIM's 'country / region' field")
    s.set_defaults(func=_submission)
    h = sub.add_parser("searchpath", help="print the Hydra override that makes agent=geovla selectable in NAVSIM")
    h.set_defaults(func=_searchpath)
    d = sub.add_parser("sample-data", help="print the folder of the NAVSIM metric caches bundled for the tests")
    d.set_defaults(func=_sample_data)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except GeovlaError as exc:
        print(f"geovla-navsim {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
