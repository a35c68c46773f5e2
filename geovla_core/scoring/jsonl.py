"""Numbered JSON Lines: each non-blank line parsed, with ``path:line`` for error messages."""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from ..errors import GeovlaError


def json_lines(lines: Iterable[str], path: str | Path, error: type[GeovlaError]) -> Iterator[tuple[str, Any]]:
    """``(where, obj)`` per non-blank line, ``where`` being ``"path:n"`` (1-based); invalid JSON raises
    ``error`` naming the line."""
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        where = f"{path}:{n}"
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            raise error(f"{where}: invalid JSON ({exc.msg})") from None
        yield where, obj
