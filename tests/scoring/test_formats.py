"""Foreign scoring inputs go through the geovla_register_scoring_formats hook; without a reader the
error names the package to install."""

from __future__ import annotations

import os
import subprocess
import sys
import types
from pathlib import Path

import pytest

from geovla_core import hookimpl, register_plugin, unregister_plugin
from geovla_core.scoring import ScoringError
from geovla_core.scoring.formats import load_any_predictions, load_foreign, load_metric_cache


def _navsim_like_cache(root: Path) -> Path:
    (root / "metadata").mkdir(parents=True)
    (root / "metadata" / "metric_cache_metadata_node_0.csv").write_text("file_name\n")
    return root


def test_without_a_reader_the_error_names_the_package(tmp_path: Path):
    cache = _navsim_like_cache(tmp_path / "cache")
    env = {**os.environ, "GEOVLA_DISABLE_PLUGIN_AUTOLOAD": "1"}
    r = subprocess.run([sys.executable, "-m", "geovla_core", "evaluate", "--metric-cache", str(cache),
                        "--predictions", str(tmp_path / "x.json")], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert "looks like a NAVSIM metric cache" in r.stderr and "pip install geovla-adapter-navsim" in r.stderr


class _Scenes:
    kind = "scenes"

    def __init__(self, scenes):
        self.scenes = scenes

    def can_read(self, path):
        return Path(path).name == "mine"

    def load(self, path):
        return self.scenes


class _Broken:
    kind = "predictions"

    def can_read(self, path):
        raise RuntimeError("boom")

    def load(self, path):  # pragma: no cover - never reached
        raise AssertionError


@pytest.fixture
def plugin():
    module = types.ModuleType("plugin_formats")
    module.geovla_register_scoring_formats = hookimpl(lambda register: (
        register("mine", _Scenes(["scene-a"])), register("broken", _Broken())))
    name = register_plugin(module, module.__name__)
    yield module
    unregister_plugin(name)


def test_dispatch_through_the_hook(plugin, tmp_path: Path):
    (tmp_path / "mine").mkdir()
    assert load_metric_cache(tmp_path / "mine") == ["scene-a"]
    other = tmp_path / "other"
    other.mkdir()
    with pytest.raises(ScoringError, match="reads this as a scene cache|recognises this as a scene cache"):
        load_foreign(other, "scenes")
    pkl = tmp_path / "p.preds"
    pkl.write_bytes(b"\x80\x04.")
    with pytest.raises(ScoringError, match=r"broken \(plugin plugin_formats\) failed in can_read: RuntimeError: boom"):
        load_any_predictions(pkl)
