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
