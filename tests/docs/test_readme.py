"""The README's "Use it from Python" example, extracted and run as written in an empty folder."""

from __future__ import annotations

import subprocess
import sys

import pytest

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("_geovla_docs", Path(__file__).with_name("_docs.py"))
_docs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_docs)
ROOT = _docs.ROOT
blocks = _docs.blocks
clean_env = _docs.clean_env
section = _docs.section

TEXT = (ROOT / "README.md").read_text(encoding="utf-8")


@pytest.mark.slow
@pytest.mark.requires_plugins("hf", "dynvla")  # the example's planner and its default backbone
def test_use_it_from_python_runs_as_written_from_any_folder(tmp_path):
    (code,) = blocks(section(TEXT, "Use it from Python"), "python")
    (tmp_path / "example.py").write_text(code)
    out = subprocess.run([sys.executable, "example.py"], cwd=tmp_path, env=clean_env(), capture_output=True,
                         text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-4000:]
    assert out.stdout.splitlines() == ["(8, 3)", "(8, 3)"], out.stdout
    assert (tmp_path / "scenes").is_dir() and (tmp_path / "geoqa").is_dir()


def test_the_first_two_commands_install_and_run():
    setup = blocks(section(TEXT, "Install and run"), "bash")[0]
    lines = [line for line in setup.splitlines() if line and not line.startswith("#")]
    assert lines[0].endswith("bash scripts/install.sh && geovla quickstart")
    assert lines[1].endswith("bash scripts/install.sh && python -m pytest")
