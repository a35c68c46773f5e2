"""Loading scoring scenes: a JSONL (or .jsonl.gz) file of ``navsim-ref-scene/1`` objects, or a planning
scene dataset directory (converted with :mod:`.from_scene`)."""

from __future__ import annotations

import gzip
import zlib
from collections.abc import Iterator
from pathlib import Path

from .errors import SceneFormatError
from .jsonl import json_lines
from .scene import ScoringScene, scene_from_dict


def iter_scene_file(path: str | Path) -> Iterator[ScoringScene]:
    """Scenes of a JSONL file; a line may be a scene object or ``{"scene": {...}, ...}`` (the fixtures)."""
    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    try:
        with opener(path, "rt", encoding="utf-8") as f:
            for where, obj in json_lines(f, path, SceneFormatError):
                if isinstance(obj, dict) and isinstance(obj.get("scene"), dict):
                    obj = obj["scene"]
                yield scene_from_dict(obj, where=where)
    except (EOFError, gzip.BadGzipFile, zlib.error) as exc:
        raise SceneFormatError(f"{path}: truncated or corrupt gzip file ({exc})") from None
    except UnicodeDecodeError:
        raise SceneFormatError(f"{path}: not UTF-8 text (scene files are UTF-8 JSON Lines)") from None


def load_scenes(path: str | Path) -> list[ScoringScene]:
    """Scoring scenes from a JSONL file or from a scene dataset directory (``scenes.jsonl`` inside)."""
    path = Path(path)
    if path.is_file():
        return list(iter_scene_file(path))
    if path.is_dir():
        direct = sorted(path.glob("*.scoring.jsonl")) + sorted(path.glob("*.scoring.jsonl.gz"))
        if direct:
            return [s for f in direct for s in iter_scene_file(f)]
        from .from_scene import scoring_scenes_from_dataset

        return scoring_scenes_from_dataset(path)
    raise SceneFormatError(f"{path}: no such scene file or directory")
