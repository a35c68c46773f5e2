"""Every bundled sample map loads through ``geovla map info`` with the map-source plugins of this
repository (a format whose plugin is not installed is skipped, not failed)."""

from __future__ import annotations

import importlib

import pytest

from geovla_core.cli.main import main
from geovla_core.maps import sample_maps
from geovla_core.plugins import get_plugin_manager, reset_plugin_manager

PLUGINS = {
    "commonroad": "geovla_plugin_commonroad.plugin",
    "lanelet2": "geovla_plugin_lanelet2.plugin",
    "opendrive": "geovla_plugin_opendrive.plugin",
}


@pytest.fixture
def with_plugin(monkeypatch):
    def use(folder: str) -> None:
        try:
            module = importlib.import_module(PLUGINS[folder])
        except ImportError as exc:
            pytest.skip(f"{PLUGINS[folder]} not installed: {exc}")
        monkeypatch.setenv("GEOVLA_DISABLE_PLUGIN_AUTOLOAD", "1")
        reset_plugin_manager()
        get_plugin_manager().register(module, f"{folder}-under-test")

    yield use
    reset_plugin_manager()


@pytest.mark.filterwarnings("ignore::geovla_core.maps.MapWarning")
@pytest.mark.parametrize("path", sample_maps(), ids=lambda p: p.name)
def test_sample_loads_through_map_info(path, with_plugin, capsys):
    with_plugin(path.parent.name)
    assert main(["map", "info", str(path), "--json"]) == 0
    out = capsys.readouterr().out
    assert '"lanes": ' in out and '"lanes": 0,' not in out
