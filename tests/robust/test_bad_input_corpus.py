"""The bad-input corpus (tests/data/bad-inputs, written by its make_corpus.py): every map, predictions file,
scene file or dataset, Geo-QA file, checkpoint and plugin in it is driven through what a user would run,
and must give exactly the answer expected.json names: a one-line error matching it (never a traceback),
exit 3 with the reason for scored-but-invalid scenes, a plugin failure recorded while the host keeps
working, or a correct result."""

from __future__ import annotations

import gzip
import importlib.util
import json
import re
from pathlib import Path

import pytest

from geovla_core.cli.main import main

CORPUS = Path(__file__).resolve().parents[1] / "data" / "bad-inputs"
EXPECTED = json.loads((CORPUS / "expected.json").read_text())
FIXTURES = Path(__file__).resolve().parents[1] / "data" / "navsim-fixtures" / "scenes.jsonl.gz"


@pytest.fixture(scope="module")
def scoring_scenes(tmp_path_factory):
    path = tmp_path_factory.mktemp("fixture") / "scenes.jsonl"
    with gzip.open(FIXTURES, "rt", encoding="utf-8") as f:
        path.write_text(next(f) + next(f), encoding="utf-8")
    return path


def _cli(argv, capsys):
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _command(rel: str, path: Path, scenes: Path, tmp_path: Path) -> list[str]:
    if "cmd" in EXPECTED[rel]:
        return EXPECTED[rel]["cmd"].format(path=path, tmp=tmp_path).split()
    kind = rel.split("/")[0]
    if kind == "maps":
        return ["map", "info", str(path)]
    if kind == "predictions":
        return ["evaluate", "--scenes", str(scenes), "--predictions", str(path)]
    if kind == "scenes":
        return ["evaluate", "--scenes", str(path), "--human"]
    if kind == "geoqa":
        answers = tmp_path / "answers.json"
        answers.write_text("{}")
        return ["qa", "probe", str(path), "--answers", str(answers)]
    if rel.startswith("checkpoints/planner-"):
        return ["plan", "--planner", str(path.parent if path.is_file() else path), "--input", str(tmp_path / "x.json")]
    raise AssertionError(rel)


def _load_plugin(rel: str, path: Path, monkeypatch):
    """The plugin file loaded the way an installed entry point is: through importlib.metadata."""
    import importlib.metadata as md

    from geovla_core.plugins import GeovlaPluginManager

    name = path.stem

    class EP:
        value = f"corpus.{name}"
        dist = None

        def __init__(self):
            self.name = name

        def load(self):
            spec = importlib.util.spec_from_file_location(f"geovla_corpus_{name}", path)
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            return module

    monkeypatch.setattr(md, "entry_points", lambda group: [EP()] if group == "geovla" else [])
    manager = GeovlaPluginManager()
    manager.load_builtins()
    manager.load_entrypoints()
    registries = manager.registries()
    return manager, registries


@pytest.mark.parametrize("rel", [pytest.param(r, marks=pytest.mark.requires_plugins("lanelet2")) if r.endswith(".osm") else r
                                 for r in sorted(EXPECTED)])
def test_corpus_entry(rel, scoring_scenes, tmp_path, capsys, monkeypatch):
    expect = EXPECTED[rel]
    path = CORPUS / rel
    assert path.exists(), f"{rel}: rerun tests/data/bad-inputs/make_corpus.py"
    monkeypatch.chdir(tmp_path)
    if rel.startswith("plugins/"):
        manager, registries = _load_plugin(rel, path, monkeypatch)
        reasons = [f"{f.stage} failed: {f.reason}" for f in manager.failures if f.name == path.stem]
        assert reasons and re.search(expect["failure"], " | ".join(reasons)), reasons
        assert "pdms" in registries["scorer"]  # the host keeps its built-ins
        return
    if rel.startswith("checkpoints/stage1/"):
        from geovla_core.recipe.checkpoint import CheckpointError, load_checkpoint

        with pytest.raises(CheckpointError, match=expect["error"]) as info:
            load_checkpoint(path)
        assert len(str(info.value).splitlines()) == 1
        return
    code, out, err = _cli(_command(rel, path, scoring_scenes, tmp_path), capsys)
    assert "Traceback" not in out + err
    if "error" in expect:
        assert code == 1, (rel, code, out[-300:], err[-300:])
        *warned, last = err.strip().splitlines()
        assert all(w.startswith("geovla: warning: ") for w in warned), err  # warnings first, one line each
        lines = [last]
        assert last.startswith("geovla ") and ": error: " in last, err
        assert re.search(expect["error"], lines[0]), lines[0]
    elif "exit3" in expect:
        assert code == 3, (rel, code, err[-300:])
        assert re.search(expect["exit3"], out + err), out + err
    else:
        assert code == 0, (rel, code, err[-300:])
        assert re.search(expect["ok"], out), out
