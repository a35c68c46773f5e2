"""A build killed with SIGKILL leaves its hidden ``.NAME.partial-*`` sibling; the next build of the same output
removes it and succeeds. A live writer's sibling is never touched (geovla_core.atomic.remove_stale_partials)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from geovla_core.atomic import INCOMPLETE, STALE_PARTIAL_AGE_S, AtomicDir, _host, _start_time, remove_stale_partials
from geovla_core.cli.main import main
from geovla_core.scenes.dataset import SceneDataset
from geovla_core.scenes.scene import bundled_maps_dir

MAP = str(bundled_maps_dir() / "opendrive" / "simple_4way_intersection.xodr")
BUILD = ["scenes", "build", "--maps", MAP, "--no-logged", "--size", "16x32"]


def _partials(out):
    return sorted(p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.partial-"))


def _wait_for_partial(out, proc, exclude=None, timeout=120.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        found = [p for p in _partials(out) if (p / INCOMPLETE).exists() and p != exclude]
        if found:
            return found[0]
        assert proc.poll() is None, "the writer ended before it was killed"
        time.sleep(0.01)
    raise AssertionError("the writer made no partial output")


def _live_writer(out):
    """A writer that holds its partial output open until its stdin closes."""
    code = textwrap.dedent(f"""
        import sys
        from geovla_core.atomic import AtomicDir
        d = AtomicDir({str(out)!r}, what="scene dataset")
        print(d.path, flush=True)
        sys.stdin.read()
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    return proc, proc.stdout.readline().strip()


def test_sigkilled_build_is_cleaned_up_by_the_next_build_and_a_live_writer_is_left_alone(tmp_path):
    out = tmp_path / "scenes"
    live, live_path = _live_writer(out)  # a concurrent writer of the same output, alive throughout
    live_partial = tmp_path / os.path.basename(live_path)
    try:
        killed = subprocess.Popen([sys.executable, "-m", "geovla_core", *BUILD, "--out", str(out), "--n", "2000"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            left = _wait_for_partial(out, killed, exclude=live_partial)
        finally:
            killed.send_signal(signal.SIGKILL)
            killed.wait()
        assert killed.returncode == -signal.SIGKILL and left.is_dir() and not out.exists()  # what SIGKILL leaves

        assert main([*BUILD, "--out", str(out), "--n", "4"]) == 0  # the next build of the same output
        assert len(SceneDataset(out)) == 4
        assert not left.exists()  # the dead writer's partial is gone
        assert _partials(out) == [live_partial] and (live_partial / INCOMPLETE).exists()  # the live one's is kept
    finally:
        live.stdin.close()
        live.wait(timeout=60)


def _make(parent, name, age_s=0.0):
    path = parent / name
    path.mkdir()
    (path / INCOMPLETE).write_text("unfinished\n")
    if age_s:
        t = time.time() - age_s
        os.utime(path, (t, t))
    return path


def test_which_siblings_count_as_stale(tmp_path):
    out, me = tmp_path / "qa", os.getpid()
    host = _host()
    own = _make(tmp_path, f".qa.partial-{host}-{me}-{_start_time(me)}-0123abcd")  # this live process
    reused = _make(tmp_path, f".qa.partial-{host}-{me}-1-0123abce")  # this pid, but another process's start
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    gone = _make(tmp_path, f".qa.partial-{host}-{int(dead.stdout)}-0-0123abcf")  # its process has ended
    far_new = _make(tmp_path, ".qa.partial-otherhost-1-0-0123abd0")  # another host: cannot be checked
    far_old = _make(tmp_path, ".qa.partial-otherhost-1-0-0123abd1", age_s=STALE_PARTIAL_AGE_S + 60)
    legacy_new = _make(tmp_path, ".qa.partial-0123abd2")
    legacy_old = _make(tmp_path, ".qa.partial-0123abd3", age_s=STALE_PARTIAL_AGE_S + 60)
    old_copy = _make(tmp_path, f".qa.old-{host}-{int(dead.stdout)}-0-0123abd4")  # the only copy while qa is missing
    other = _make(tmp_path, f".qa2.partial-{host}-{int(dead.stdout)}-0-0123abd5")  # another output's
    removed = remove_stale_partials(out)
    assert sorted(removed) == sorted([gone, far_old, legacy_old] + ([reused] if _start_time(me) != "0" else []))
    assert all(p.exists() for p in (own, far_new, legacy_new, old_copy, other))
    out.mkdir()
    assert remove_stale_partials(out) == [old_copy]  # once the output exists again, the old copy is garbage


def test_an_atomic_dir_names_its_writer(tmp_path):
    d = AtomicDir(tmp_path / "out")
    try:
        assert d.path.name.startswith(f".out.partial-{_host()}-{os.getpid()}-")
        assert remove_stale_partials(tmp_path / "out") == [] and d.path.exists()
    finally:
        d.abort()


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="POSIX signals")
def test_a_killed_single_file_write_is_cleaned_up(tmp_path):
    target = tmp_path / "results.json"
    code = textwrap.dedent(f"""
        import sys
        from geovla_core.atomic import atomic_file
        with atomic_file({str(target)!r}) as fh:
            fh.write("half")
            fh.flush()
            print("ready", flush=True)
            sys.stdin.read()
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert len(_partials(target)) == 1 and not target.exists()
    from geovla_core.atomic import atomic_write_text

    atomic_write_text(target, "{}")
    assert target.read_text() == "{}" and _partials(target) == []
