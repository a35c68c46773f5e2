"""Where ``geovla reproduce`` keeps finished work: one JSON file per run, written atomically, so a killed
reproduction resumes without redoing a finished run and never reads a half-written one."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any, Callable

from ..errors import ConfigError, DatasetError

DONE = ".complete.json"


def write_json_atomic(path: Path, obj: Any) -> None:
    """``obj`` as JSON at ``path``: written to a temporary name beside it, then renamed over it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=1, default=float, allow_nan=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def write_text_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


class RunStore:
    """``root/runs/<key>.json`` for finished runs; ``root/<artefact>/.complete.json`` for finished artefacts."""

    def __init__(self, root: Path):
        self.root = root
        (root / "runs").mkdir(parents=True, exist_ok=True)

    def path(self, key: str) -> Path:
        return self.root / "runs" / f"{key}.json"

    def get(self, key: str) -> dict[str, Any] | None:
        p = self.path(key)
        if not p.is_file():
            return None
        try:
            return json.loads(p.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{p}: unreadable run result ({exc}); delete it to redo that run") from None

    def put(self, key: str, result: dict[str, Any]) -> None:
        write_json_atomic(self.path(key), result)

    def artefact(self, name: str, build: Callable[[Path], dict[str, Any] | None], fingerprint: dict[str, Any]) -> Path:
        """The directory ``root/name``, built by ``build(dir)`` unless a complete one for the same
        ``fingerprint`` (the settings it was built from) is there; an incomplete one is removed first, a
        complete one for other settings is an error (runs already stored were scored on it)."""
        directory = self.root / name
        marker = directory / DONE
        if marker.is_file():
            try:
                stored = json.loads(marker.read_text(encoding="utf-8")).get("fingerprint")
            except json.JSONDecodeError:
                stored = None
            if stored == fingerprint:
                return directory
            if stored is not None:  # complete, for other settings: never delete what other runs were scored on
                changed = sorted(k for k in set(stored) | set(fingerprint) if stored.get(k) != fingerprint.get(k))
                raise ConfigError(f"{directory}: was built with other settings ({', '.join(changed)} differ); "
                                  f"use another output_dir, or delete {directory} to rebuild it")
        if directory.exists():
            shutil.rmtree(directory)
        directory.mkdir(parents=True)
        info = build(directory) or {}
        write_json_atomic(marker, {"fingerprint": fingerprint, "info": info})
        return directory
