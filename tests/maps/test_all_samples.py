"""Every sample map bundled with geovla-core loads through ``geovla map info`` with the core's built-in map
sources alone (entry-point plugins off): the core's bundled data is readable by what the core installs."""

from __future__ import annotations

import pytest

from geovla_core._builtin_plugins import BUILTIN_PLUGINS
from geovla_core.cli.main import main
from geovla_core.maps import sample_maps
from geovla_core.plugins import get_plugin_manager, get_registry, reset_plugin_manager


@pytest.fixture
def builtins_only(monkeypatch):
    monkeypatch.setenv("GEOVLA_DISABLE_PLUGIN_AUTOLOAD", "1")
    reset_plugin_manager()
    yield
    reset_plugin_manager()


@pytest.mark.filterwarnings("ignore::geovla_core.maps.MapWarning")
@pytest.mark.parametrize("path", sample_maps(), ids=lambda p: p.name)
def test_sample_loads_through_map_info_with_the_core_alone(path, builtins_only, capsys):
    assert main(["map", "info", str(path), "--json"]) == 0
    out = capsys.readouterr().out
    assert '"lanes": ' in out and '"lanes": 0,' not in out


def test_the_built_in_map_sources_are_registered_through_the_hook(builtins_only):
    assert {"commonroad", "opendrive"} <= set(get_registry("map_source").names())
    records = get_plugin_manager().records
    assert {n for n in BUILTIN_PLUGINS if "maps.formats" in n} <= {n for n, r in records.items() if r.source == "builtin"}


def test_every_bundled_format_has_a_built_in_reader():
    suffixes = {p.suffix for p in sample_maps()}
    assert suffixes == {".xml", ".xodr"}  # Lanelet2's sample ships with geovla-plugin-lanelet2, which reads it
