"""The plugin manager: isolation, strict mode, API version checks, registries' errors."""

from __future__ import annotations

import types

import pytest

from geovla_core import PluginError, UnknownNameError, hookimpl
from geovla_core.plugins import GeovlaPluginManager


def make_plugin(name: str, **hooks) -> types.ModuleType:
    module = types.ModuleType(name)
    for hook_name, fn in hooks.items():
        setattr(module, hook_name, hookimpl(fn))
    return module


def planners(*names):
    def geovla_register_planners(register):
        for n in names:
            register(n, lambda config=None: None, description=f"planner {n}")
    return geovla_register_planners


def test_registry_lists_known_names_on_unknown(manager):
    manager.register(make_plugin("p1", geovla_register_planners=planners("alpha", "beta")), "p1")
    reg = manager.registry("planner")
    assert reg.names() == ["alpha", "beta"]
    assert manager.records["p1"].registered == {"planner": ["alpha", "beta"]}
    with pytest.raises(UnknownNameError, match=r"unknown planner 'alpah' \(did you mean 'alpha'\?\); known: alpha, beta"):
        reg.get("alpah")


def test_misspelled_hook_is_reported_and_others_load(manager):
    bad = types.ModuleType("bad")
    bad.geovla_register_planner = hookimpl(lambda register: None)  # missing the final "s"
    with pytest.raises(PluginError, match="matches no hook spec.*did you mean 'geovla_register_planners'"):
        manager.register(bad, "bad")
    manager.register(make_plugin("good", geovla_register_planners=planners("ok")), "good")
    assert manager.registry("planner").names() == ["ok"]
    assert [f.name for f in manager.failures] == ["bad"]


def test_wrong_hook_arguments_are_reported(manager):
    plugin = make_plugin("args", geovla_register_planners=lambda register, extra: None)
    with pytest.raises(PluginError, match="args"):
        manager.register(plugin, "args")
    assert manager.pm.get_plugin("args") is None  # pluggy leaves it registered; we clean up


def test_raising_registration_is_isolated(manager):
    def boom(register):
        register("half", lambda config=None: None)
        raise RuntimeError("model file missing")

    manager.register(make_plugin("boom", geovla_register_planners=boom), "boom")
    manager.register(make_plugin("fine", geovla_register_planners=planners("fine")), "fine")
    assert manager.registry("planner").names() == ["fine"]  # nothing half-registered
    (failure,) = manager.failures
    assert failure.name == "boom" and failure.stage == "register" and "model file missing" in failure.reason


def test_duplicate_and_bad_registrations_tell_the_author_what_to_fix(manager):
    manager.register(make_plugin("a", geovla_register_planners=planners("same")), "a")
    manager.register(make_plugin("b", geovla_register_planners=planners("same")), "b")
    manager.register(make_plugin("c", geovla_register_scorers=lambda register: register("x", object())), "c")
    manager.register(make_plugin("d", geovla_register_map_sources=lambda register: register("", object())), "d")
    manager.registries()
    reasons = {f.name: f.reason for f in manager.failures}
    assert "already registered by plugin 'a'" in reasons["b"]
    assert "scorer 'x' must provide __call__" in reasons["c"]
    assert "name '' must be a non-empty string" in reasons["d"]


def test_strict_mode_raises(monkeypatch):
    monkeypatch.setenv("GEOVLA_STRICT_PLUGINS", "1")
    strict = GeovlaPluginManager()
    with pytest.raises(PluginError, match="boom"):
        strict.register(make_plugin("boom", geovla_register_planners=lambda register: 1 / 0), "boom")
        strict.registries()


def test_api_version_mismatch_is_one_sentence(manager):
    old = make_plugin("old", geovla_register_planners=planners("old"))
    old.geovla_api = "<1.0"
    with pytest.raises(PluginError) as info:
        manager.register(old, "old")
    message = str(info.value)
    assert "supports geovla core API <1.0" in message and "provides API 1.0" in message and "\n" not in message
    odd = make_plugin("odd", geovla_register_planners=planners("odd"))
    odd.geovla_api = "one point oh"
    with pytest.raises(PluginError, match="not a version range"):
        manager.register(odd, "odd")


def test_unregister_rebuilds_registries(manager):
    name = manager.register(make_plugin("tmp", geovla_register_planners=planners("tmp")), "tmp")
    assert "tmp" in manager.registry("planner")
    manager.unregister(name)
    assert "tmp" not in manager.registry("planner")


def test_unknown_registry_kind(manager):
    with pytest.raises(UnknownNameError, match="known: backbone, planner"):
        manager.registry("decoders")


def test_entry_point_isolation_with_faked_metadata(manager, monkeypatch):
    """Discovery without installing: fake importlib.metadata.entry_points."""
    import importlib.metadata as md


    good = make_plugin("fake_good", geovla_register_planners=planners("from-ep"))
    good.geovla_api = ">=1.0,<2"

    class FakeDist:
        metadata = {"Name": "geovla-plugin-fake"}
        version = "9.9"

    class FakeEP:
        def __init__(self, name, value, target):
            self.name, self.value, self._target, self.dist = name, value, target, FakeDist()

        def load(self):
            if isinstance(self._target, Exception):
                raise self._target
            return self._target

    eps = [FakeEP("good", "fake.good", good), FakeEP("good", "fake.good", good),  # editable-install twin
           FakeEP("broken", "fake.broken", ImportError("No module named 'torchvision'"))]
    monkeypatch.setattr(md, "entry_points", lambda group: eps if group == "geovla" else [])
    manager.load_entrypoints()
    assert manager.registry("planner").names() == ["from-ep"]
    rec = manager.records["good"]
    assert (rec.distribution, rec.version, rec.source) == ("geovla-plugin-fake", "9.9", "entrypoint")
    (failure,) = manager.failures
    assert failure.name == "broken" and failure.distribution == "geovla-plugin-fake"
    assert "No module named 'torchvision'" in failure.reason

    monkeypatch.setenv("GEOVLA_PLUGINS", "good,missing")
    only = type(manager)()
    only.load_entrypoints()
    assert list(only.records) == ["good"]
    assert "no such entry point" in only.failures[0].reason
    monkeypatch.setenv("GEOVLA_DISABLE_PLUGIN_AUTOLOAD", "1")  # the process-wide manager then loads none
    from geovla_core.plugins import get_plugin_manager, reset_plugin_manager

    reset_plugin_manager()
    try:
        assert all(r.source == "builtin" for r in get_plugin_manager().records.values())
    finally:
        reset_plugin_manager()
