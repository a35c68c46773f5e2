"""Real distributions, installed with pip into a throwaway directory and found through entry points.

The subprocess sees the throwaway directory first on ``sys.path`` and loads only the entry points it
names (``GEOVLA_PLUGINS``), so the test does not depend on what else is installed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DISTS = {
    "template": ROOT / "plugins" / "geovla-plugin-template",
    "broken": ROOT / "tests" / "data" / "plugins" / "geovla-plugin-broken",
    "oldapi": ROOT / "tests" / "data" / "plugins" / "geovla-plugin-oldapi",
}


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    target = tmp_path_factory.mktemp("site")
    build = tmp_path_factory.mktemp("build")
    for path in DISTS.values():
        # copy so setuptools' build/ and egg-info/ land in tmp, not in the source tree
        src = build / path.name
        subprocess.run(["cp", "-r", str(path), str(src)], check=True)
        subprocess.run(
            [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
             "--no-index", "--target", str(target), str(src)],
            check=True, capture_output=True,
        )
    return target


def geovla(site: Path, *args: str, **env: str) -> subprocess.CompletedProcess:
    environ = {k: v for k, v in os.environ.items() if not k.startswith("GEOVLA_")}
    environ.update(PYTHONPATH=os.pathsep.join([str(site), str(ROOT)]), **env)
    return subprocess.run([sys.executable, "-m", "geovla_core", *args], capture_output=True, text=True, env=environ)


def test_installed_template_is_discovered_through_its_entry_point(site):
    out = geovla(site, "plugins", "--json", GEOVLA_PLUGINS="template")
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout)
    (rec,) = [p for p in info["plugins"] if p["name"] == "template"]
    assert rec["source"] == "entrypoint"
    assert (rec["distribution"], rec["version"]) == ("geovla-plugin-template", "0.1.0")
    assert rec["hooks"] == ["geovla_register_backbones", "geovla_register_planners"]
    assert rec["registered"] == {"backbone": ["template-conv"], "planner": ["template"]}
    assert info["registries"]["planner"]["template"]["plugin"] == "template"
    assert not info["failures"]


def test_broken_plugin_is_named_and_others_still_load(site):
    out = geovla(site, "plugins", GEOVLA_PLUGINS="template,broken,oldapi")
    assert out.returncode == 0, out.stderr
    assert "template  [entrypoint]  geovla-plugin-template 0.1.0" in out.stdout
    assert "broken from geovla-plugin-broken 0.0.1: import failed: ModuleNotFoundError: No module named 'geovla_missing_dependency'" in out.stdout
    assert "oldapi from geovla-plugin-oldapi 0.0.1: api failed: supports geovla core API >=0.1,<1.0" in out.stdout


def test_strict_mode_turns_the_failure_into_an_error(site):
    out = geovla(site, "plugins", GEOVLA_PLUGINS="template,broken", GEOVLA_STRICT_PLUGINS="1")
    assert out.returncode != 0
    assert "plugin 'broken' (distribution geovla-plugin-broken 0.0.1) failed at import" in out.stderr
    assert "No module named 'geovla_missing_dependency'" in out.stderr
    assert "Traceback" not in out.stderr


def test_autoload_can_be_disabled(site):
    out = geovla(site, "plugins", "--json", GEOVLA_DISABLE_PLUGIN_AUTOLOAD="1")
    assert out.returncode == 0
    assert all(p["source"] == "builtin" for p in json.loads(out.stdout)["plugins"])
