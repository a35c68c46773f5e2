"""Reading YAML configs with one-sentence errors: a missing file, a YAML syntax error (with its line and
column), and values whose type differs from the bundled defaults (``scenes.n=many``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .errors import ConfigError

__all__ = ["load_yaml", "check_types_like"]


def load_yaml(path: str | Path) -> Any:
    """``OmegaConf.load(path)`` with a :class:`ConfigError` for a missing, unreadable or malformed file."""
    import yaml
    from omegaconf import DictConfig, OmegaConf

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    try:
        node = OmegaConf.load(path)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(path)
        what = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{where}: invalid YAML ({what})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a UTF-8 text file") from None
    if not isinstance(node, DictConfig):
        raise ConfigError(f"{path}: a config must be a mapping of keys to values, got a {type(node).__name__}")
    return node


def _kind(value: Any) -> str | None:
    if isinstance(value, bool):
        return "a boolean (true/false)"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    return None


def check_types_like(defaults: Any, merged: Any, where: str = "config", prefix: str = "") -> None:
    """Every scalar of ``merged`` whose key has an int, float or bool default must have that type
    (an int is accepted for a float); raises naming the key, the value and the expected type."""
    from omegaconf import DictConfig

    for key in defaults:
        if key not in merged:
            continue
        d, m = defaults._get_node(key), merged._get_node(key)
        name = f"{prefix}{key}"
        if isinstance(d, DictConfig) and isinstance(m, DictConfig):
            check_types_like(d, m, where, f"{name}.")
            continue
        dv = getattr(d, "_value", lambda: None)()
        mv = getattr(m, "_value", lambda: None)()
        want = _kind(dv)
        if want is None or mv is None or isinstance(mv, str) and mv.startswith("${"):
            continue
        ok = isinstance(mv, bool) if isinstance(dv, bool) else (
            isinstance(mv, int) and not isinstance(mv, bool) if isinstance(dv, int) else
            isinstance(mv, (int, float)) and not isinstance(mv, bool))
        if not ok:
            raise ConfigError(f"{where}: {name} = {mv!r} must be {want}")
