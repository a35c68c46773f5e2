"""The one config loader: a typed schema per job, YAML files that only override it, dotlist overrides.

    cfg = load_config(Stage1Config, "pretrain", ["optim.lr=1e-4"])      # a bundled config by name
    cfg = load_config(Stage1Config, "my_run.yaml")                        # or a file, a dict, a schema object

Each job's ``@dataclass`` schema is the single source of defaults (:class:`~geovla_core.recipe.config.Stage1Config`,
:class:`~geovla_core.recipe.stage2.Stage2Config`, :class:`~geovla_core.recipe.jobs.FinetuneJob`,
:class:`~geovla_core.quickstart.config.QuickstartConfig`); the YAML files shipped in ``geovla_core/configs``
(package data, named without a path: ``"finetune_tiny"``) hold only what differs from it. Layers merge in
order (schema defaults, then each source, then the ``key=value`` overrides); a wrong key or a value of the
wrong type is a :class:`~geovla_core.ConfigError` naming the file and the key's full path. A schema may
define ``validate()`` (called last; it returns the config or raises ``ConfigError``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from importlib.resources import files
from pathlib import Path
from typing import Any, TypeVar

from .errors import ConfigError

__all__ = ["bundled_config", "bundled_configs", "load_config", "load_node", "to_dict"]

T = TypeVar("T")


def bundled_configs() -> list[str]:
    """Names of the configs shipped with geovla-core (``pretrain``, ``finetune_tiny``, ...)."""
    root = Path(str(files("geovla_core") / "configs"))
    return sorted(p.stem for p in root.glob("*.yaml"))


def bundled_config(name: str) -> Path:
    """The path of a bundled config by name (``"finetune_tiny"`` or ``"finetune_tiny.yaml"``)."""
    stem = name[:-5] if name.endswith(".yaml") else name
    path = Path(str(files("geovla_core") / "configs" / f"{stem}.yaml"))
    if not path.is_file():
        raise ConfigError(f"no config file {name!r} and no bundled config of that name; bundled: "
                          f"{', '.join(bundled_configs())}")
    return path


def _resolve_path(source: str | Path) -> Path:
    path = Path(source).expanduser()
    if path.is_file():
        return path
    if isinstance(source, str) and "/" not in source and "\\" not in source:
        return bundled_config(source)  # a bare name: a config shipped as package data
    raise ConfigError(f"{source}: config file not found")


def _layer(source: Any, schema: type) -> tuple[Any, str]:
    """One OmegaConf layer and the label its errors carry."""
    from omegaconf import DictConfig, OmegaConf

    if isinstance(source, (str, Path)):
        from .yamlload import load_yaml  # syntax errors with line:column, a non-mapping named

        path = _resolve_path(source)
        return load_yaml(path), str(path)
    if dataclasses.is_dataclass(source) and not isinstance(source, type):
        if not isinstance(source, schema):
            raise ConfigError(f"expected a {schema.__name__}, got a {type(source).__name__}")
        return OmegaConf.structured(source), f"{schema.__name__} object"
    if isinstance(source, DictConfig):
        return source, "config"
    if isinstance(source, Mapping):
        return OmegaConf.create(_plain(source)), "config"
    raise ConfigError(f"a {schema.__name__} config must be a YAML path, a bundled config name, a dict or a "
                      f"{schema.__name__}, got {type(source).__name__}")


def _plain(value: Any) -> Any:
    """Dicts/lists of plain values; dataclass objects inside become dicts (OmegaConf cannot hold arbitrary objects)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def _merge(schema: type, sources: Sequence[Any], overrides: Sequence[str]) -> tuple[Any, Any]:
    """(typed OmegaConf node, schema object) of the merged layers; errors name the layer and the key's path."""
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} must look like key=value (e.g. optim.lr=1e-4)")
    merged = OmegaConf.structured(schema)
    label = ""
    try:
        for source in sources:
            if source is None:
                continue
            node, label = _layer(source, schema)
            merged = OmegaConf.merge(merged, node)
        label = "command-line override"
        merged = OmegaConf.merge(merged, OmegaConf.from_dotlist(list(overrides)))
        label = ""
        obj = OmegaConf.to_object(merged)
    except OmegaConfBaseException as exc:
        key = getattr(exc, "full_key", None) or ""
        msg = getattr(exc, "msg", None) or str(exc)
        msg = msg.splitlines()[0] if msg else type(exc).__name__
        where = f"{label}: " if label else ""
        raise ConfigError(f"{where}{f'key {key!r}: ' if key else ''}{msg}") from None
    validate = getattr(obj, "validate", None)
    return merged, (validate() if callable(validate) else obj)


def load_config(schema: type[T], *sources: Any, overrides: Sequence[str] = ()) -> T:
    """A validated ``schema`` instance: its defaults, then ``sources`` in order (YAML paths, bundled config
    names, dicts or ``schema`` objects; ``None`` is skipped), then the dotlist ``overrides``."""
    live = [s for s in sources if s is not None]
    if len(live) == 1 and isinstance(live[0], schema) and not overrides:
        validate = getattr(live[0], "validate", None)
        return validate() if callable(validate) else live[0]  # already typed: nothing to parse again
    return _merge(schema, live, overrides)[1]


def load_node(schema: type, *sources: Any, overrides: Sequence[str] = ()) -> Any:
    """As :func:`load_config`, but the merged typed OmegaConf node (validated the same way) instead of the object."""
    return _merge(schema, sources, overrides)[0]


def to_dict(config: Any) -> dict[str, Any]:
    """A schema object as plain nested dicts (for JSON, logs and results files)."""
    return dataclasses.asdict(config)
