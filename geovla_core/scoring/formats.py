"""Foreign scoring inputs through the ``geovla_register_scoring_formats`` hook.

``geovla evaluate --metric-cache PATH`` (scene caches such as NAVSIM's) and ``--predictions FILE`` in a
foreign format (such as a NAVSIM submission pickle) are read by whichever installed plugin's reader says
``can_read(path)``; the core holds no format code. When none does, the error says which package reads
what the path looks like.
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

from .errors import ScoringError

# what a path looks like -> the package whose plugin reads it (shown when no installed reader can)
_NAVSIM_HINT = "pip install geovla-adapter-navsim (reads NAVSIM v1.1 metric caches and submission pickles)"


def _hint(path: Path, kind: str) -> str:
    if kind == "scenes" and path.is_dir() and (any((path / "metadata").glob("*.csv"))
                                               or any(path.glob("*/*/*/metric_cache.pkl"))):
        return f"it looks like a NAVSIM metric cache: {_NAVSIM_HINT}"
    if path.name == "metric_cache.pkl" or path.suffix == ".pkl":
        return f"a NAVSIM pickle? {_NAVSIM_HINT}"
    return f"for NAVSIM data: {_NAVSIM_HINT}"


def readers(kind: str) -> list[Any]:
    """The registered readers of ``kind`` (``"scenes"`` or ``"predictions"``), by name."""
    from ..plugins import get_registry

    return [e for e in get_registry("scoring_format") if getattr(e.obj, "kind", None) == kind]


def load_foreign(path: str | Path, kind: str, workers: int = 1) -> Any:
    """``load(path)`` of the first reader of ``kind`` whose ``can_read(path)`` is true (``workers`` is passed
    to a ``load`` that accepts it)."""
    path = Path(path)
    if not path.exists():
        raise ScoringError(f"{path}: no such file or directory")
    what = "a scene cache" if kind == "scenes" else "a predictions file"
    skipped = []
    for entry in readers(kind):
        try:
            ok = bool(entry.obj.can_read(path))
        except Exception as exc:  # noqa: BLE001 - a broken plugin must not take the command down
            skipped.append(f"{entry.name} (plugin {entry.plugin}) failed in can_read: {type(exc).__name__}: {exc}")
            continue
        if ok:
            if workers > 1 and "workers" in inspect.signature(entry.obj.load).parameters:
                return entry.obj.load(path, workers=workers)
            return entry.obj.load(path)
    names = [e.name for e in readers(kind)]
    extra = f"; {'; '.join(skipped)}" if skipped else ""
    if any(n.startswith("navsim") for n in names):  # the NAVSIM readers are installed and said no
        raise ScoringError(f"{path}: none of the installed readers ({', '.join(names)}) recognises this as {what}"
                           f"{' (NAVSIM metric cache: a folder with metadata/*.csv or <log>/<scenario_type>/<token>/metric_cache.pkl)' if kind == 'scenes' else ' (NAVSIM submission: a .pkl file)'}{extra}")
    raise ScoringError(f"{path}: no installed scoring-format plugin reads this as {what} (readers: "
                       f"{', '.join(names) or 'none installed'}); {_hint(path, kind)}{extra}")


def load_metric_cache(path: str | Path, workers: int = 1) -> list:
    """Scoring scenes of a foreign scene cache (``geovla evaluate --metric-cache``)."""
    scenes = load_foreign(path, "scenes", workers=workers)
    if not scenes:
        raise ScoringError(f"{path}: the scene cache holds no scenes")
    return list(scenes)


def load_any_predictions(path: str | Path) -> dict[str, Any]:
    """geovla's JSON / JSONL predictions, or a foreign predictions file through a plugin."""
    from .predictions import load_predictions

    path = Path(path)
    if path.suffix in (".json", ".jsonl") or not path.is_file():
        return load_predictions(path)
    return load_foreign(path, "predictions")
