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


@pytest.fixture(autouse=True)
def _requires_plugins(request):
    """``@pytest.mark.requires_plugins("hf", "dynvla")``: a test of the installed distribution set (the
    quickstart, the README's examples). The named entry points are registered in-process for the test even
    when ``GEOVLA_DISABLE_PLUGIN_AUTOLOAD=1`` (so the core's suite runs the same either way); the test is
    skipped, naming them, when they are not installed."""
    marker = request.node.get_closest_marker("requires_plugins")
    if marker is None:
        yield
        return
    import importlib.metadata as metadata

    from geovla_core.plugins import get_plugin_manager, register_plugin, unregister_plugin

    eps = {ep.name: ep for ep in metadata.entry_points(group="geovla")}
    missing = [name for name in marker.args if name not in eps]
    if missing:
        pytest.skip(f"needs the geovla plugin(s) {', '.join(missing)} installed (scripts/install.sh installs them)")
    manager, added = get_plugin_manager(), []
    for name in marker.args:
        if name not in manager.records:
            added.append(register_plugin(eps[name].load(), name))
    try:
        yield
    finally:
        for name in added:
            unregister_plugin(name)
