"""load_map's choice of source, its errors, and the ``geovla map`` CLI (with an in-process source,
so the test does not depend on which plugins are installed)."""

from __future__ import annotations

import json
import types
from pathlib import Path

import pytest

from geovla_core import hookimpl
from geovla_core.cli.main import main
from geovla_core.maps import (
    LoggedTrack,
    MapError,
    find_map_source,
    head_contains,
    load_map,
    load_tracks,
    sample_map,
    sample_maps,
)
from geovla_core.maps import synthetic as sy
from geovla_core.plugins import get_plugin_manager, reset_plugin_manager


class _StraightSource:
    """Reads a one-line JSON file {"lanes": n, "length": L} into a synthetic straight road."""

    name = "straightjson"
    suffixes = (".road.json",)

    def can_load(self, path):
        return str(path).endswith(".road.json")

    def load(self, path):
        spec = json.loads(Path(path).read_text())
        m = sy.straight_road(spec["lanes"], length=spec["length"])
        m.source_path = str(path)
        return m

    def load_tracks(self, path):
        return [LoggedTrack("1", "car", 4.5, 1.8, 0.1, [0.0, 0.1], [[0, 1], [1, 1]], [0, 0], [10, 10])]


@pytest.fixture
def registered(monkeypatch):
    monkeypatch.setenv("GEOVLA_DISABLE_PLUGIN_AUTOLOAD", "1")
    reset_plugin_manager()
    plugin = types.SimpleNamespace()

    @hookimpl
    def geovla_register_map_sources(register):
        register("straightjson", _StraightSource())

    plugin.geovla_register_map_sources = geovla_register_map_sources
    get_plugin_manager().register(plugin, "test-straight")
    yield
    reset_plugin_manager()


def test_load_map_dispatches_by_suffix(registered, tmp_path):
    f = tmp_path / "a.road.json"
    f.write_text('{"lanes": 2, "length": 50}')
    assert find_map_source(f)[0] == "straightjson"
    m = load_map(f)
    assert len(m.lanes) == 2 and m.total_lane_length == pytest.approx(100.0)
    assert len(load_tracks(f)) == 1


def test_unsupported_format_lists_known_sources(registered, tmp_path):
    f = tmp_path / "x.kml"
    f.write_text("<kml/>")
    with pytest.raises(MapError, match=r"x\.kml: unsupported map format \(XML, but no reader knows its root element\); known map sources: commonroad \(\.xml\), opendrive \(\.xodr\), straightjson \(\.road\.json\)"):
        load_map(f)
    with pytest.raises(MapError, match="no such map file"):
        load_map(tmp_path / "missing.xml")


def test_cli_info_and_plot(registered, tmp_path, capsys):
    f = tmp_path / "a.road.json"
    f.write_text('{"lanes": 3, "length": 120}')
    assert main(["map", "info", str(f)]) == 0
    out = capsys.readouterr().out
    assert "lanes:             3 (3 drivable" in out and "total lane length: 360.0 m" in out
    assert "logged tracks:     1" in out
    assert main(["map", "info", str(f), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["lanes"] == 3 and info["extent"] == [0.0, 0.0, 120.0, 10.5]
    png = tmp_path / "m.png"
    assert main(["map", "plot", str(f), "-o", str(png), "--dpi", "40"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = tmp_path / "bad.kml"
    bad.write_text("x")
    assert main(["map", "info", str(bad)]) == 1
    assert "unsupported map format" in capsys.readouterr().err


def test_bundled_samples_are_present():
    names = {p.name for p in sample_maps()}
    assert {"USA_US101-4_1_T-1.xml", "simple_4way_intersection.xodr"} <= names
    assert sample_map("USA_Peach-4_8_T-1").name == "USA_Peach-4_8_T-1.xml"
    with pytest.raises(MapError, match="no bundled sample map"):
        sample_map("nope")


def test_head_contains_sniffs_the_first_bytes_only(tmp_path):
    f = tmp_path / "m.xodr"
    f.write_bytes(b'<?xml version="1.0"?>\n<OpenDRIVE>' + b" " * 5000 + b"<osm")
    assert head_contains(f, b"<OpenDRIVE")
    assert not head_contains(f, b"<osm")  # beyond the first 4096 bytes
    assert head_contains(f, b"<osm", nbytes=6000)
    assert not head_contains(tmp_path / "missing.xodr", b"<OpenDRIVE")  # unreadable: False, not an error
    assert not head_contains(tmp_path, b"<OpenDRIVE")  # a directory
