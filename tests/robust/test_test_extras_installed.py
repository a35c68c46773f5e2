"""Issue 18 item 17: every package's [test] extra is installed (scripts/install.sh installs them), so no
test is skipped for a dependency an install would provide (e.g. pyxodr, the OpenDRIVE reader's oracle)."""

from __future__ import annotations

import importlib.metadata as md
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[2]
PYPROJECTS = [ROOT / "pyproject.toml", *sorted(ROOT.glob("plugins/*/pyproject.toml")),
              *sorted(ROOT.glob("adapters/*/pyproject.toml"))]


def _test_requirements():
    for path in PYPROJECTS:
        extras = tomllib.loads(path.read_text()).get("project", {}).get("optional-dependencies", {})
        for req in extras.get("test", []):
            yield pytest.param(path, Requirement(req), id=f"{path.parent.name}:{Requirement(req).name}")


@pytest.mark.parametrize("pyproject, req", list(_test_requirements()))
def test_test_extra_is_installed(pyproject, req):
    try:
        version = md.version(req.name)
    except md.PackageNotFoundError:
        pytest.fail(f"{req} (the [test] extra of {pyproject.relative_to(ROOT)}) is not installed; "
                    f"run bash scripts/install.sh")
    assert req.specifier.contains(version, prereleases=True), f"{req.name} {version} does not satisfy {req}"


def test_install_script_installs_every_test_extra():
    script = (ROOT / "scripts" / "install.sh").read_text()
    assert '"${pkg}[test]"' in script and "grep -qE '^test" in script
