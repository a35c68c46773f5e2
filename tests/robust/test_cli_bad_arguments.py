"""Issue 18 item 11: every subcommand driven with bad arguments answers with a one-line error (or the
argparse usage line), never a traceback; a closed stdout pipe ends quietly."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from geovla_core.cli.main import main
from geovla_core.scenes.scene import bundled_maps_dir

MAP = str(bundled_maps_dir() / "opendrive" / "simple_4way_intersection.xodr")

@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    (d / "empty.xml").write_text("")
    (d / "garbage.json").write_text("{not json")
    (d / "garbage.yaml").write_text("a: [unclosed\n")
    (d / "list.json").write_text("[1, 2]")
    (d / "noplanner.yaml").write_text("data: {scenes: x}\n")
    (d / "emptydir").mkdir()
    (d / "afile").write_text("x")
    (d / "input.json").write_text(json.dumps({"image": "missing.png", "history": [[0, 0, 0]] * 4,
                                              "ego_state": {}, "command": "left"}))
    return d

def cases(d):
    m, g, e, f = MAP, str(d / "garbage.json"), str(d / "emptydir"), str(d / "afile")
    nope = str(d / "nope")
    return {
        "map info missing": ["map", "info", nope],
        "map info dir": ["map", "info", e],
        "map info empty": ["map", "info", str(d / "empty.xml")],
        "map info bad source": ["map", "info", m, "--source", "nope"],
        "map plot bad suffix": ["map", "plot", m, "-o", str(d / "x.xyz")],
        "map plot dir": ["map", "plot", m, "-o", e],
        "map plot bad parent": ["map", "plot", m, "-o", f + "/x.png"],
        "map plot bad dpi": ["map", "plot", m, "--dpi", "many"],
        "map plot zero dpi": ["map", "plot", m, "--dpi", "0", "-o", str(d / "z.png")],
        "map no action": ["map"],
        "qa build missing scenes": ["qa", "build", "--scenes", nope, "--out", str(d / "qa1")],
        "qa build scenes is file": ["qa", "build", "--scenes", f, "--out", str(d / "qa2")],
        "qa build n=0": ["qa", "build", "--scenes", e, "--out", str(d / "qa3"), "--n", "0"],
        "qa build out is file": ["qa", "build", "--scenes", e, "--out", f],
        "qa build bad kind": ["qa", "build", "--scenes", e, "--out", str(d / "qa4"), "--kind", "x"],
        "qa build bad limit": ["qa", "build", "--scenes", e, "--out", str(d / "qa5"), "--limit-scenes", "-1"],
        "qa stats missing": ["qa", "stats", nope],
        "qa stats empty dir": ["qa", "stats", e],
        "qa stats garbage": ["qa", "stats", g],
        "qa probe missing": ["qa", "probe", nope, "--answers", g],
        "scenes build missing map": ["scenes", "build", "--maps", nope, "--out", str(d / "s1")],
        "scenes build bad size": ["scenes", "build", "--maps", m, "--out", str(d / "s2"), "--size", "big"],
        "scenes build zero size": ["scenes", "build", "--maps", m, "--out", str(d / "s3"), "--size", "0x0"],
        "scenes build n=0": ["scenes", "build", "--maps", m, "--out", str(d / "s4"), "--n", "0"],
        "scenes build workers=0": ["scenes", "build", "--maps", m, "--out", str(d / "s5"), "--n", "2",
                                   "--workers", "0"],
        "scenes build out is file": ["scenes", "build", "--maps", m, "--out", f, "--n", "2"],
        "scenes build empty map": ["scenes", "build", "--maps", str(d / "empty.xml"), "--out", str(d / "s6")],
        "scenes show missing": ["scenes", "show", nope],
        "scenes show bad output": ["scenes", "show", e, "-o", str(d / "x.txt")],
        "pretrain missing config": ["pretrain", nope],
        "pretrain garbage config": ["pretrain", str(d / "garbage.yaml")],
        "pretrain bad override": ["pretrain", "geovla_core/configs/pretrain.yaml", "novalue"],
        "pretrain no data": ["pretrain", str(bundled_maps_dir().parents[1] / "configs" / "pretrain.yaml")],
        "pretrain data missing": ["pretrain", str(bundled_maps_dir().parents[1] / "configs" / "pretrain.yaml"),
                                  f"data.path={nope}"],
        "finetune missing config": ["finetune", nope],
        "finetune no planner": ["finetune", str(d / "noplanner.yaml")],
        "finetune garbage config": ["finetune", str(d / "garbage.yaml")],
        "finetune unknown planner": ["finetune", str(d / "noplanner.yaml"), "planner.name=nope"],
        "plan missing planner": ["plan", "--planner", nope, "--input", g],
        "plan planner is file": ["plan", "--planner", f, "--input", g],
        "evaluate missing scenes": ["evaluate", "--scenes", nope, "--human"],
        "evaluate scenes garbage": ["evaluate", "--scenes", g, "--human"],
        "evaluate scenes empty dir": ["evaluate", "--scenes", e, "--human"],
        "evaluate unknown scorer": ["evaluate", "--scenes", e, "--human", "--scorer", "nope"],
        "evaluate workers=0": ["evaluate", "--scenes", e, "--human", "--workers", "0"],
        "quickstart missing config": ["quickstart", nope + ".yaml"],
        "quickstart garbage config": ["quickstart", str(d / "garbage.yaml")],
        "quickstart bad override": ["quickstart", "scenes.n=0", "oops"],
        "quickstart bad value": ["quickstart", "scenes.n=many", f"output_dir={d / 'q1'}"],
        "quickstart negative n": ["quickstart", "scenes.n=-5", f"output_dir={d / 'q2'}"],
        "unknown command": ["nope"],
    }

CASES = list(cases.__code__.co_consts)  # placeholder for ids, replaced below

@pytest.mark.parametrize("name", list(cases(__import__("pathlib").Path("/x")).keys()))
def test_bad_arguments_give_one_line_errors(files, name, capsys):
    argv = cases(files)[name]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: usage + one error line, exit 2
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code not in (0, None), f"{argv} succeeded"
    assert err, f"{argv}: no message"
    assert "Traceback" not in "\n".join(err)
    last = err[-1]
    assert last.startswith("geovla") and "error" in last, last
    assert len(last) < 600

def test_closed_pipe_ends_quietly():
    exe = shutil.which("geovla") or f"{sys.executable} -m geovla_core"
    cmd = [*exe.split(), "map", "info", MAP, "--json"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()  # the reader is gone before the first write, as with `| head -0`
    err = p.stderr.read().decode()
    p.wait(timeout=120)
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    assert p.returncode == 141

def test_broken_pipe_in_process(monkeypatch, capsys):
    class Closed:
        def write(self, s):
            raise BrokenPipeError(32, "Broken pipe")

        def flush(self):
            raise BrokenPipeError(32, "Broken pipe")

        def fileno(self):
            raise OSError("no fd")

    monkeypatch.setattr(sys, "stdout", Closed())
    assert main(["map", "info", MAP]) == 141
