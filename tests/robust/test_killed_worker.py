"""A build whose worker process is killed from outside (SIGKILL, as the out-of-memory killer does) ends in one
error line that names the task and the signal, with no traceback and no output (geovla_core.executors)."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

import geovla_core.qa.build as qa_build
import geovla_core.scenes.build as scenes_build
from geovla_core.cli.main import main
from geovla_core.scenes.scene import bundled_maps_dir

MAP = str(bundled_maps_dir() / "opendrive" / "simple_4way_intersection.xodr")
_STALL = {}  # set before the workers fork: {"flag": path, "real": the wrapped task function}


def _stall_first(task):
    """The first task to arrive writes its worker's pid and waits to be killed; the others run as usual."""
    try:
        fd = os.open(_STALL["flag"], os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return _STALL["real"](task)
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    time.sleep(120)
    return _STALL["real"](task)


def _kill_when_stalled(flag, killed):
    end = time.monotonic() + 120
    while time.monotonic() < end:
        try:
            pid = int(open(flag).read() or 0)
        except (FileNotFoundError, ValueError):
            pid = 0
        if pid:
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)
            return
        time.sleep(0.01)


def _run_with_killed_worker(monkeypatch, tmp_path, module, name, argv, capsys):
    flag = tmp_path / "stalled.pid"
    monkeypatch.setitem(_STALL, "flag", str(flag))
    monkeypatch.setitem(_STALL, "real", getattr(module, name))
    monkeypatch.setattr(module, name, _stall_first)
    killed: list[int] = []
    killer = threading.Thread(target=_kill_when_stalled, args=(flag, killed), daemon=True)
    killer.start()
    code = main(argv)
    killer.join(timeout=5)
    err = capsys.readouterr().err
    assert killed, "no worker stalled"
    assert "Traceback" not in err, err
    errors = [line[line.index("geovla "):] for line in err.replace("\r", "\n").splitlines() if "error:" in line]
    assert len(errors) == 1, err  # progress bars aside, one line
    return code, errors[0], killed[0]


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("killed-worker") / "scenes"
    assert main(["scenes", "build", "--maps", MAP, "--no-logged", "--size", "16x32", "--n", "8", "--out", str(out)]) == 0
    return out


def _no_output(out):
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.partial-")]


def test_qa_build_with_a_sigkilled_worker_fails_in_one_line(monkeypatch, tmp_path, scene_dir, capsys):
    out = tmp_path / "qa"
    code, err, pid = _run_with_killed_worker(
        monkeypatch, tmp_path, qa_build, "scan_chunk",
        ["qa", "build", "--scenes", str(scene_dir), "--out", str(out), "--n", "10", "--split", "all", "--workers", "2"],
        capsys)
    assert code == 1 and err.startswith("geovla qa: error: task "), err
    assert f"local worker process {pid} was killed by SIGKILL" in err
    _no_output(out)


def test_scenes_build_with_a_sigkilled_worker_fails_in_one_line(monkeypatch, tmp_path, capsys):
    out = tmp_path / "scenes"
    code, err, pid = _run_with_killed_worker(
        monkeypatch, tmp_path, scenes_build, "_task",
        ["scenes", "build", "--maps", MAP, "--no-logged", "--size", "16x32", "--n", "200", "--workers", "2",
         "--out", str(out)], capsys)
    assert code == 1 and err.startswith("geovla scenes: error: task "), err
    assert f"local worker process {pid} was killed by SIGKILL" in err
    _no_output(out)
