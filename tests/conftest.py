"""Shared fixtures. Tests never depend on which plugins happen to be installed: plugin tests use a
fresh manager with autoload off, and register objects in-process, unregistering them afterwards."""

from __future__ import annotations

import pytest

from geovla_core.plugins import GeovlaPluginManager


@pytest.fixture
def manager(monkeypatch) -> GeovlaPluginManager:
    """A manager that has loaded nothing (not even the built-ins)."""
    monkeypatch.delenv("GEOVLA_STRICT_PLUGINS", raising=False)
    return GeovlaPluginManager()


_ADDED_FOR: dict[str, list[str]] = {}


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    """``@pytest.mark.requires_plugins("hf", "dynvla")``: a test of the installed distribution set (the
    quickstart, the README's examples). The named entry points are registered in-process for the test, before
    any fixture (module-scoped ones included), even when ``GEOVLA_DISABLE_PLUGIN_AUTOLOAD=1``, so the core's
    suite runs the same either way; the test is skipped, naming them, when they are not installed."""
    marker = item.get_closest_marker("requires_plugins")
    if marker is None:
        return
    import importlib.metadata as metadata

    from geovla_core.plugins import get_plugin_manager, register_plugin

    eps = {ep.name: ep for ep in metadata.entry_points(group="geovla")}
    missing = [name for name in marker.args if name not in eps]
    if missing:
        pytest.skip(f"needs the geovla plugin(s) {', '.join(missing)} installed (scripts/install.sh installs them)")
    manager = get_plugin_manager()
    _ADDED_FOR[item.nodeid] = [register_plugin(eps[n].load(), n) for n in marker.args if n not in manager.records]


@pytest.hookimpl(trylast=True)
def pytest_runtest_teardown(item):
    from geovla_core.plugins import unregister_plugin

    for name in _ADDED_FOR.pop(item.nodeid, []):
        unregister_plugin(name)
