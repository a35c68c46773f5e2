"""Plugin discovery, isolation and the registries built from the registration hooks.

Each plugin is loaded on its own: one that fails to import, declares an incompatible core API, has a
hook implementation matching no spec, or raises while registering is recorded as a
:class:`PluginFailure` (entry-point name, distribution, reason) and the others still load.

Environment switches:
    ``GEOVLA_STRICT_PLUGINS=1``          any plugin failure raises :class:`PluginError`.
    ``GEOVLA_PLUGINS=a,b``               load only these entry points (built-ins always load).
    ``GEOVLA_DISABLE_PLUGIN_AUTOLOAD=1`` the process-wide manager loads no entry points (built-ins only).
"""

from __future__ import annotations

import difflib
import importlib
import importlib.metadata as metadata
import os
import re
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any, Callable, Iterator

import pluggy
from packaging.specifiers import InvalidSpecifier, SpecifierSet
from packaging.version import Version

from . import hookspecs
from ._builtin_plugins import BUILTIN_PLUGINS
from .errors import PluginError, RegistrationError, UnknownNameError
from .version import API_VERSION, __version__

ENTRY_POINT_GROUP = "geovla"

#: registry kind -> (hook name, what a registered object must offer)
KINDS: dict[str, tuple[str, tuple[str, ...]]] = {
    "backbone": ("geovla_register_backbones", ("__call__",)),
    "planner": ("geovla_register_planners", ("__call__",)),
    "scorer": ("geovla_register_scorers", ("__call__",)),
    "map_source": ("geovla_register_map_sources", ("load", "can_load")),
    "scene_source": ("geovla_register_scene_sources", ("scenes",)),
    "qa_generator": ("geovla_register_qa_generators", ("generate",)),
    "scoring_format": ("geovla_register_scoring_formats", ("can_read", "load")),
}
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")


# A plugin's import or hook may raise anything, sys.exit() included (SystemExit); only Ctrl-C reaches the host.
_PLUGIN_FAULTS = BaseException


def _reraise_interrupt(exc: BaseException) -> None:
    if isinstance(exc, KeyboardInterrupt):
        raise exc


def _env_flag(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() in {"1", "true", "yes", "on"}


@dataclass
class PluginFailure:
    """A plugin that could not be loaded or could not register, and why."""

    name: str
    distribution: str | None
    version: str | None
    stage: str  # import | api | validate | register
    reason: str

    def __str__(self) -> str:
        dist = f" (distribution {self.distribution} {self.version or ''})".replace(" )", ")") if self.distribution else ""
        return f"plugin '{self.name}'{dist} failed at {self.stage}: {self.reason}"


@dataclass
class PluginRecord:
    """A loaded plugin: where it came from, which hooks it implements and what it registered."""

    name: str
    distribution: str | None
    version: str | None
    source: str  # builtin | entrypoint | inprocess
    hooks: list[str] = field(default_factory=list)
    registered: dict[str, list[str]] = field(default_factory=dict)


@dataclass
class Entry:
    name: str
    obj: Any
    plugin: str
    description: str = ""


class Registry:
    """Named things of one kind (planners, scorers, ...), with errors that list the known names."""

    def __init__(self, kind: str, entries: dict[str, Entry]):
        self.kind = kind
        self._entries = entries

    def names(self) -> list[str]:
        return sorted(self._entries)

    def entry(self, name: str) -> Entry:
        try:
            return self._entries[name]
        except KeyError:
            known = ", ".join(self.names()) or "none"
            close = difflib.get_close_matches(name, self.names(), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            label = self.kind.replace("_", " ")
            raise UnknownNameError(f"unknown {label} '{name}'{hint}; known: {known}") from None

    def get(self, name: str) -> Any:
        return self.entry(name).obj

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[Entry]:
        return iter(self._entries[n] for n in self.names())

    def __len__(self) -> int:
        return len(self._entries)


class GeovlaPluginManager:
    """pluggy's PluginManager plus isolation, provenance and registries."""

    def __init__(self) -> None:
        self.pm = pluggy.PluginManager(hookspecs.PROJECT_NAME)
        self.pm.add_hookspecs(hookspecs)
        self.records: dict[str, PluginRecord] = {}
        self.failures: list[PluginFailure] = []
        self._registries: dict[str, Registry] | None = None
        self.strict = _env_flag("GEOVLA_STRICT_PLUGINS")

    # ----------------------------------------------------------------- loading
    def load_builtins(self) -> None:
        for module_path in BUILTIN_PLUGINS:
            try:
                module = importlib.import_module(module_path)
            except _PLUGIN_FAULTS as exc:  # a broken built-in is still reported, not fatal
                _reraise_interrupt(exc)
                self._fail(module_path, "geovla-core", __version__, "import", f"{type(exc).__name__}: {exc}")
                continue
            self._add(module, module_path, "geovla-core", __version__, "builtin", check_api=False)

    def load_entrypoints(self) -> None:
        """Load the ``geovla`` entry points (``GEOVLA_PLUGINS`` selects); called by :func:`get_plugin_manager`
        unless ``GEOVLA_DISABLE_PLUGIN_AUTOLOAD`` is set."""
        wanted = {n.strip() for n in os.environ.get("GEOVLA_PLUGINS", "").split(",") if n.strip()} or None
        seen: dict[str, str] = {}
        for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
            if wanted is not None and ep.name not in wanted:
                continue
            dist = ep.dist.metadata["Name"] if ep.dist is not None else None
            version = ep.dist.version if ep.dist is not None else None
            if ep.name in seen:
                if seen[ep.name] != ep.value:  # same name, different code: a real clash
                    self._fail(ep.name, dist, version, "import",
                               f"entry point name already used by '{seen[ep.name]}'; rename one of them")
                continue  # the same entry point seen twice (editable installs): harmless
            seen[ep.name] = ep.value
            try:
                plugin = ep.load()
            except _PLUGIN_FAULTS as exc:
                _reraise_interrupt(exc)
                self._fail(ep.name, dist, version, "import", f"{type(exc).__name__}: {exc}")
                continue
            self._add(plugin, ep.name, dist, version, "entrypoint", check_api=True)
        for name in sorted((wanted or set()) - set(seen)):
            self._fail(name, None, None, "import", "named in GEOVLA_PLUGINS but no such entry point is installed")

    def register(self, plugin: object, name: str | None = None) -> str:
        """Register an in-process plugin (a module or object with ``@hookimpl`` functions); returns its name."""
        name = name or getattr(plugin, "__name__", None) or repr(plugin)
        if not self._add(plugin, name, None, None, "inprocess", check_api=hasattr(plugin, "geovla_api")):
            raise PluginError(str(self.failures[-1]))
        return name

    def unregister(self, name: str) -> None:
        if self.pm.get_plugin(name) is not None:
            self.pm.unregister(name=name)
        self.records.pop(name, None)
        self.failures = [f for f in self.failures if f.name != name]
        self._registries = None

    def _fail(self, name: str, dist: str | None, version: str | None, stage: str, reason: str) -> None:
        failure = PluginFailure(name, dist, version, stage, reason)
        self.failures.append(failure)
        if self.strict:
            raise PluginError(str(failure))

    def _add(self, plugin: object, name: str, dist: str | None, version: str | None, source: str,
             check_api: bool) -> bool:
        if check_api and not self._api_compatible(plugin, name, dist, version):
            return False
        unknown = [
            attr for attr in dir(plugin)
            if self.pm.parse_hookimpl_opts(plugin, attr) is not None and not self._is_spec(attr)
        ]
        if unknown:
            hints = []
            for attr in unknown:
                close = difflib.get_close_matches(attr, [k[0] for k in KINDS.values()], n=1)
                hints.append(f"'{attr}'" + (f" (did you mean '{close[0]}'?)" if close else ""))
            self._fail(name, dist, version, "validate", "hook implementation matches no hook spec: " + ", ".join(hints))
            return False
        try:
            self.pm.register(plugin, name=name)
        except (pluggy.PluginValidationError, ValueError) as exc:
            if self.pm.get_plugin(name) is not None:
                self.pm.unregister(name=name)
            self._fail(name, dist, version, "validate", str(exc))
            return False
        hooks = sorted(h.name for h in self.pm.get_hookcallers(plugin) or [])
        self.records[name] = PluginRecord(name, dist, version, source, hooks)
        self._registries = None
        return True

    def _is_spec(self, attr: str) -> bool:
        caller = getattr(self.pm.hook, attr, None)
        return caller is not None and caller.spec is not None

    def _api_compatible(self, plugin: object, name: str, dist: str | None, version: str | None) -> bool:
        declared = getattr(plugin, "geovla_api", None)
        if declared is None:
            self._fail(name, dist, version, "api",
                       f"declares no supported core API range; add e.g. geovla_api = \">={API_VERSION},<2\" to the module")
            return False
        try:
            ok = Version(API_VERSION) in SpecifierSet(str(declared))
        except InvalidSpecifier:
            self._fail(name, dist, version, "api", f"geovla_api = {declared!r} is not a version range like \">=1.0,<2\"")
            return False
        if not ok:
            self._fail(name, dist, version, "api",
                       f"supports geovla core API {declared} but this geovla-core {__version__} provides API {API_VERSION}; "
                       f"upgrade the plugin or install a matching geovla-core")
        return ok

    # ---------------------------------------------------------------- registries
    def registries(self) -> dict[str, Registry]:
        if self._registries is None:
            self._registries = self._build_registries()
        return self._registries

    def registry(self, kind: str) -> Registry:
        if kind not in KINDS:
            raise UnknownNameError(f"unknown registry kind '{kind}'; known: {', '.join(KINDS)}")
        return self.registries()[kind]

    def _build_registries(self) -> dict[str, Registry]:
        tables: dict[str, dict[str, Entry]] = {kind: {} for kind in KINDS}
        for record in self.records.values():
            record.registered = {}
        for kind, (hook_name, required) in KINDS.items():
            for impl in getattr(self.pm.hook, hook_name).get_hookimpls():
                pending: dict[str, Entry] = {}
                register = self._register_callback(kind, required, impl.plugin_name, tables[kind], pending)
                try:
                    impl.function(register=register)
                except _PLUGIN_FAULTS as exc:
                    _reraise_interrupt(exc)
                    self.failures = [f for f in self.failures if not (f.name == impl.plugin_name and f.stage == "register")]
                    record = self.records.get(impl.plugin_name)
                    self._fail(impl.plugin_name, record.distribution if record else None,
                               record.version if record else None, "register",
                               f"{hook_name} raised {type(exc).__name__}: {exc}")
                    continue
                tables[kind].update(pending)
                if impl.plugin_name in self.records and pending:
                    self.records[impl.plugin_name].registered[kind] = sorted(pending)
        return {kind: Registry(kind, table) for kind, table in tables.items()}

    @staticmethod
    def _register_callback(kind: str, required: tuple[str, ...], plugin: str, existing: dict[str, Entry],
                           pending: dict[str, Entry]) -> Callable[..., None]:
        label = kind.replace("_", " ")

        def register(name: str, obj: Any, *, description: str = "") -> None:
            if not isinstance(name, str) or not _NAME_RE.match(name):
                raise RegistrationError(f"{label} name {name!r} must be a non-empty string of letters, digits, '_', '-' or '.'")
            missing = [m for m in required if not callable(getattr(obj, m, None))]
            if missing:
                raise RegistrationError(f"{label} '{name}' must provide {', '.join(missing)} (got {type(obj).__name__})")
            if name in existing or name in pending:
                owner = (existing.get(name) or pending[name]).plugin
                raise RegistrationError(f"{label} '{name}' is already registered by plugin '{owner}'; choose another name")
            pending[name] = Entry(name, obj, plugin, description)

        return register


class LazyFactory:
    """A registered factory named by ``"package.module:Attr.path"``, imported on its first call.

    Registering ``lazy_factory("geovla_plugin_dynvla.planner_dynvla:DynVLAPlanner.from_config")`` lets a
    plugin's hook run (``geovla plugins``, ``geovla --help``) without importing torch or the model code.
    """

    def __init__(self, target: str, description: str = ""):
        module, sep, attr = target.partition(":")
        if not sep or not module or not attr:
            raise RegistrationError(f"lazy factory {target!r} must look like 'package.module:Attr' or "
                                    f"'package.module:Class.method'")
        self.target, self._module, self._attr = target, module, attr
        self.__doc__ = description or f"imports {target} when first called"

    def resolve(self) -> Callable[..., Any]:
        """The factory itself (imports its module)."""
        try:
            obj: Any = importlib.import_module(self._module)
        except _PLUGIN_FAULTS as exc:
            _reraise_interrupt(exc)
            raise PluginError(f"factory {self.target}: cannot import {self._module} ({type(exc).__name__}: {exc})") from None
        for part in self._attr.split("."):
            try:
                obj = getattr(obj, part)
            except AttributeError:
                raise PluginError(f"factory {self.target}: {self._module} has no attribute {self._attr!r}") from None
        if not callable(obj):
            raise PluginError(f"factory {self.target} is not callable")
        return obj

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.resolve()(*args, **kwargs)

    def __repr__(self) -> str:
        return f"lazy_factory({self.target!r})"


def lazy_factory(target: str, description: str = "") -> LazyFactory:
    """A factory that imports ``"package.module:Attr"`` when first called (see :class:`LazyFactory`)."""
    return LazyFactory(target, description)


_MANAGER: GeovlaPluginManager | None = None


def get_plugin_manager() -> GeovlaPluginManager:
    """The process-wide manager, loading built-ins and entry points on first use."""
    global _MANAGER
    if _MANAGER is None:
        manager = GeovlaPluginManager()
        _MANAGER = manager
        try:
            manager.load_builtins()
            if not _env_flag("GEOVLA_DISABLE_PLUGIN_AUTOLOAD"):
                manager.load_entrypoints()
        except PluginError:
            _MANAGER = None
            raise
    return _MANAGER


def reset_plugin_manager() -> None:
    """Forget the process-wide manager (tests; after installing a plugin at run time)."""
    global _MANAGER
    _MANAGER = None


def get_registry(kind: str) -> Registry:
    """The registry of one kind: ``"backbone"``, ``"planner"``, ``"scorer"``, ``"map_source"``, ``"qa_generator"``."""
    return get_plugin_manager().registry(kind)


def register_plugin(plugin: ModuleType | object, name: str | None = None) -> str:
    """Register an in-process plugin on the process-wide manager; pair with :func:`unregister_plugin`."""
    return get_plugin_manager().register(plugin, name)


def unregister_plugin(name: str) -> None:
    get_plugin_manager().unregister(name)
