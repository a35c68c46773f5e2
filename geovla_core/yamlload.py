"""Reading YAML configs with one-sentence errors: a missing or unreadable file, a YAML syntax error (with its
line and column), a file that is not a mapping. Types are checked by the schemas of :mod:`geovla_core.config`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .errors import ConfigError

__all__ = ["load_yaml"]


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

