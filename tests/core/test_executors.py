"""Executors: results in task order, persistent local workers with task affinity, clear errors."""

from __future__ import annotations

import os
import signal

import pytest

from geovla_core.executors import ExecutorError, LocalExecutor, get_executor


def _pid_and_square(x: int) -> tuple[int, int]:
    return os.getpid(), x * x


def _boom(x: int) -> int:
    if x == 3:
        raise ValueError("task 3 failed")
    return x


def test_in_process_executor_keeps_order():
    ex = LocalExecutor(1)
    got = list(ex.map(_pid_and_square, range(5)))
    assert [v for _, v in got] == [0, 1, 4, 9, 16]
    assert {p for p, _ in got} == {os.getpid()}


def test_local_workers_persist_across_calls_with_affinity():
    with LocalExecutor(2, affinity=True) as ex:
        first = list(ex.map(_pid_and_square, range(6)))
        second = list(ex.map(_pid_and_square, range(6)))
    assert [v for _, v in first] == [x * x for x in range(6)]
    pids = [p for p, _ in first]
    assert os.getpid() not in pids and len(set(pids)) == 2
    assert pids[0] == pids[2] == pids[4] and pids[1] == pids[3] == pids[5]  # task i -> worker i % 2
    assert [p for p, _ in second] == pids  # the same processes, the same assignment


def test_close_ends_the_workers_and_a_later_call_starts_new_ones():
    ex = LocalExecutor(2)
    pids = {p for p, _ in ex.map(_pid_and_square, range(4))}
    ex.close()
    again = {p for p, _ in ex.map(_pid_and_square, range(4))}
    ex.close()
    assert pids and again and not pids & again


def test_a_failing_task_raises_in_the_caller():
    with LocalExecutor(2) as ex, pytest.raises(ValueError, match="task 3 failed"):
        list(ex.map(_boom, range(6)))


def test_unknown_executor_is_a_clear_error():
    with pytest.raises(ExecutorError, match="unknown executor 'spark'.*local, ray"):
        get_executor("spark")


def _sigkill_on_one(x: int) -> int:
    if x == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    return x


@pytest.mark.parametrize("affinity", [True, False])
def test_a_killed_worker_is_one_executor_error_and_the_executor_starts_afresh(affinity):
    with LocalExecutor(2, affinity=affinity) as ex:
        with pytest.raises(ExecutorError, match=r"did not finish: local worker process \d+ was killed by SIGKILL"):
            list(ex.map(_sigkill_on_one, range(4)))
        assert list(ex.map(_pid_and_square, range(4)))[3][1] == 9  # new workers replace the broken pool


class _LateExitCode:
    """A process handle whose exit code appears only on the third join, as when the pool's own thread
    wins the ``waitpid`` race and stores the code a moment later."""

    pid = 4242

    def __init__(self):
        self.joins = 0

    def join(self, timeout=None):
        self.joins += 1

    @property
    def exitcode(self):
        return -signal.SIGKILL if self.joins >= 3 else None


class _PoolOf:
    def __init__(self, *procs, broken=True):
        self._processes = {p.pid: p for p in procs}
        self._broken = "A child process terminated abruptly" if broken else False


def test_an_exit_code_read_late_still_names_the_pid_and_signal():
    from geovla_core.executors import _dead_workers

    proc = _LateExitCode()
    assert _dead_workers([_PoolOf(proc)]) == (
        "local worker process 4242 was killed by SIGKILL (out of memory, or killed from outside)")
    assert proc.joins == 3


def test_an_exit_code_stored_seconds_late_on_a_loaded_machine_still_names_the_pid(monkeypatch):
    """The pool's thread that reaped the worker stores its exit code only after 10 s (descheduled on a busy
    machine): still read, on a virtual clock that the joins advance, so nothing sleeps here."""
    import types

    import geovla_core.executors as executors

    clock = [0.0]
    monkeypatch.setattr(executors, "time", types.SimpleNamespace(monotonic=lambda: clock[0]))

    class Starved(_LateExitCode):
        def join(self, timeout=None):
            clock[0] += timeout or 0.0

        @property
        def exitcode(self):
            return -signal.SIGKILL if clock[0] >= 10.0 else None

    assert executors._dead_workers([_PoolOf(Starved())]) == (
        "local worker process 4242 was killed by SIGKILL (out of memory, or killed from outside)")


def test_a_healthy_pools_live_workers_are_not_waited_for():
    from geovla_core.executors import _dead_workers

    dead, alive = _LateExitCode(), _LateExitCode()
    alive.pid = 4343
    assert _dead_workers([_PoolOf(dead), _PoolOf(alive, broken=False)]).startswith("local worker process 4242 ")
    assert alive.joins == 0  # with affinity, the other pools' workers are alive: waiting on them ran out the wait


def test_a_worker_killed_while_tasks_are_queued_is_one_executor_error(monkeypatch):
    from concurrent.futures.process import BrokenProcessPool, ProcessPoolExecutor

    real_submit = ProcessPoolExecutor.submit
    calls = []

    def submit_breaks_on_the_third(self, fn, *args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise BrokenProcessPool("A child process terminated abruptly")
        return real_submit(self, fn, *args, **kwargs)

    monkeypatch.setattr(ProcessPoolExecutor, "submit", submit_breaks_on_the_third)
    with LocalExecutor(2) as ex:
        with pytest.raises(ExecutorError, match=r"^task 3 of 5 did not start: "):
            ex.map(_pid_and_square, range(5))
