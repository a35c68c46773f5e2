"""Issue 18 item 10: a plugin that calls sys.exit() (or raises another BaseException) at import or
registration is isolated like any failing plugin; only Ctrl-C still stops the host."""

from __future__ import annotations

import importlib.metadata as md
import sys
import types

import pytest

from geovla_core import hookimpl
from geovla_core.plugins import GeovlaPluginManager, LazyFactory
from geovla_core.errors import PluginError


def _plugin(name, fn):
    module = types.ModuleType(name)
    module.geovla_register_planners = hookimpl(fn)
    return module


def _ok(register):
    register("fine", lambda config=None: None)


class _EP:
    def __init__(self, name, exc):
        self.name, self.value, self.dist, self._exc = name, f"fake.{name}", None, exc

    def load(self):
        raise self._exc


@pytest.mark.parametrize("exc", [SystemExit(3), SystemExit(0), GeneratorExit()])
def test_exiting_registration_is_isolated(exc):
    manager = GeovlaPluginManager()

    def leave(register):
        raise exc

    manager.register(_plugin("quitter", leave), "quitter")
    manager.register(_plugin("good", _ok), "good")
    assert manager.registry("planner").names() == ["fine"]
    (failure,) = [f for f in manager.failures if f.name == "quitter"]
    assert failure.stage == "register" and type(exc).__name__ in failure.reason


def test_exiting_import_is_isolated(monkeypatch):
    manager = GeovlaPluginManager()
    monkeypatch.setattr(md, "entry_points", lambda group: [_EP("quitter", SystemExit(2))] if group == "geovla" else [])
    manager.load_entrypoints()
    (failure,) = manager.failures
    assert failure.name == "quitter" and failure.stage == "import" and "SystemExit" in failure.reason


def test_exiting_lazy_factory_is_a_plugin_error(tmp_path, monkeypatch):
    (tmp_path / "quitting_mod.py").write_text("import sys\nsys.exit(4)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(PluginError, match="cannot import quitting_mod .SystemExit"):
        LazyFactory("quitting_mod:thing")()
    sys.modules.pop("quitting_mod", None)


def test_ctrl_c_still_interrupts():
    manager = GeovlaPluginManager()

    def interrupt(register):
        raise KeyboardInterrupt

    manager.register(_plugin("ctrlc", interrupt), "ctrlc")
    with pytest.raises(KeyboardInterrupt):
        manager.registry("planner")


def test_cli_survives_an_exiting_plugin(monkeypatch, capsys):
    from geovla_core import plugins
    from geovla_core.cli.main import main

    real = plugins.GeovlaPluginManager.load_entrypoints

    def load(self):
        real(self)
        self.register(_plugin("quitter", lambda register: sys.exit(5)), "quitter")

    monkeypatch.setattr(plugins.GeovlaPluginManager, "load_entrypoints", load)
    monkeypatch.delenv("GEOVLA_DISABLE_PLUGIN_AUTOLOAD", raising=False)  # the process-wide manager loads them
    plugins.reset_plugin_manager()
    try:
        assert main(["plugins"]) == 0
        out = capsys.readouterr().out
        assert "quitter" in out and "register failed: geovla_register_planners raised SystemExit: 5" in out
    finally:
        plugins.reset_plugin_manager()
