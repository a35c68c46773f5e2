"""``geovla plugins [--json]``: every plugin, where it came from, what it registered, what failed."""

from __future__ import annotations

import argparse
import json


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("plugins", help="list installed plugins, their registrations and failures")
    p.add_argument("--json", action="store_true", help="print machine-readable JSON")
    p.set_defaults(func=run)


def collect() -> dict:
    from ..plugins import get_plugin_manager
    from ..version import API_VERSION, __version__

    manager = get_plugin_manager()
    registries = manager.registries()  # calls the registration hooks, recording their failures
    return {
        "geovla_core": {"version": __version__, "api_version": API_VERSION},
        "plugins": [
            {
                "name": r.name,
                "distribution": r.distribution,
                "version": r.version,
                "source": r.source,
                "hooks": r.hooks,
                "registered": r.registered,
            }
            for r in manager.records.values()
        ],
        "registries": {
            kind: {e.name: {"plugin": e.plugin, "description": e.description} for e in reg}
            for kind, reg in registries.items()
        },
        "failures": [f.__dict__ for f in manager.failures],
    }


def run(args: argparse.Namespace) -> int:
    info = collect()
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    core = info["geovla_core"]
    print(f"geovla-core {core['version']} (plugin API {core['api_version']})")
    for p in info["plugins"]:
        dist = f"{p['distribution']} {p['version'] or ''}".strip() if p["distribution"] else "(in-process)"
        print(f"\n{p['name']}  [{p['source']}]  {dist}")
        print(f"  hooks: {', '.join(p['hooks']) or '-'}")
        for kind, names in sorted(p["registered"].items()):
            print(f"  {kind}: {', '.join(names)}")
    if info["failures"]:
        print("\nFailed plugins (the others loaded):")
        for f in info["failures"]:
            dist = f" from {f['distribution']} {f['version'] or ''}".rstrip() if f["distribution"] else ""
            print(f"  {f['name']}{dist}: {f['stage']} failed: {f['reason']}")
    return 0
