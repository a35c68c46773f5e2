"""CONTRIBUTING.md followed literally: its files written into an empty folder, its shell steps run in a fresh
environment (which sees this one's packages but installs into its own), then its Python snippet."""

from __future__ import annotations

import pytest

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("_geovla_docs", Path(__file__).with_name("_docs.py"))
_docs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_docs)
ROOT = _docs.ROOT
blocks = _docs.blocks
child_venv = _docs.child_venv
file_blocks = _docs.file_blocks
run_shell = _docs.run_shell
section = _docs.section

TEXT = (ROOT / "CONTRIBUTING.md").read_text(encoding="utf-8")
FILES = file_blocks(TEXT)


def test_the_walkthrough_names_every_file_it_lists():
    tree = section(TEXT, "A planner plugin in six files").split("    geovla-plugin-mine/\n", 1)[1].split("\n\n")[0]
    listed = [line.strip() for line in tree.splitlines()]
    assert sorted(f"geovla-plugin-mine/{p}" for p in listed) == sorted(FILES)


def test_the_plugin_is_fewer_lines_than_the_template():
    template = ROOT / "plugins" / "geovla-plugin-template"
    theirs = sum(len(p.read_text().splitlines()) for p in [*template.rglob("*.py"), template / "pyproject.toml"])
    ours = sum(len(text.splitlines()) for text in FILES.values())
    assert ours < theirs, (ours, theirs)


@pytest.mark.slow
@pytest.mark.requires_plugins("hf")  # the walkthrough's default backbone
def test_following_contributing_md_gives_a_working_tested_plugin(tmp_path):
    for rel, text in FILES.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    bin_dir = child_venv(tmp_path / "venv")
    install = blocks(section(TEXT, "Install and see it"), "bash")[0]
    out = run_shell(install, tmp_path, bin_dir)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert "passed" in out.stdout and "failed" not in out.stdout
    assert "mine  [entrypoint]  geovla-plugin-mine 0.1.0" in out.stdout
    snippet = blocks(section(TEXT, "Install and see it"), "python")[0]
    (tmp_path / "snippet.py").write_text(snippet)
    out = run_shell("python snippet.py", tmp_path, bin_dir)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "(8, 3)" in out.stdout, out.stdout
    assert (tmp_path / "mine-planner" / "geovla_planner.json").is_file()
