"""A worker really killed (SIGKILL) while a ``map`` is still queueing its tasks, i.e. the pool breaks between two
``submit`` calls, is one ExecutorError naming the task, the worker's pid and the signal, never a raw
BrokenProcessPool traceback, and the executor starts afresh (geovla_core.executors). The kill is made to land
exactly between two submits, so the race that failed test_executors about once in 25 runs under load (before
3f6b874) happens on every run here; tests/core/test_executors.py fakes the broken submit, this kills a worker."""

from __future__ import annotations

import os
import signal
import time
from concurrent.futures import ProcessPoolExecutor

import pytest

from geovla_core.executors import ExecutorError, LocalExecutor


def _square(x: int) -> int:
    return x * x


def _sigkill_on_one(x: int) -> int:
    if x == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    return x


def _wait_broken(pool: ProcessPoolExecutor) -> None:
    end = time.monotonic() + 60
    while not pool._broken:
        assert time.monotonic() < end, "the pool never noticed its dead worker"
        time.sleep(0.01)


def _hold_last_submit(monkeypatch, before_last):
    """Run ``before_last(pool, submitted futures)`` just before the last task of the map is submitted."""
    real = ProcessPoolExecutor.submit
    futures = []

    def submit(self, fn, *args, **kwargs):
        if args == (3,):
            before_last(self, futures)
        futures.append(real(self, fn, *args, **kwargs))
        return futures[-1]

    monkeypatch.setattr(ProcessPoolExecutor, "submit", submit)


@pytest.mark.parametrize("affinity", [True, False])
def test_a_worker_dying_in_its_task_while_tasks_are_handed_out(monkeypatch, affinity):
    _hold_last_submit(monkeypatch, lambda pool, futures: _wait_broken(pool))  # task 1 has killed its worker
    with LocalExecutor(2, affinity=affinity) as ex:
        with pytest.raises(ExecutorError, match=r"^task 4 of 4 did not start: local worker process \d+ was "
                                                r"killed by SIGKILL"):
            list(ex.map(_sigkill_on_one, range(4)))
        monkeypatch.undo()
        assert list(ex.map(_square, range(4))) == [0, 1, 4, 9]  # new workers replace the broken pool


def test_an_idle_worker_killed_while_tasks_are_handed_out(monkeypatch):
    def kill_idle(pool, futures):  # task 3 goes to worker 1 (affinity), which has finished task 1: kill it idle
        futures[1].result(timeout=60)
        (proc,) = pool._processes.values()
        os.kill(proc.pid, signal.SIGKILL)
        _wait_broken(pool)

    _hold_last_submit(monkeypatch, kill_idle)
    with LocalExecutor(2, affinity=True) as ex:
        with pytest.raises(ExecutorError, match=r"^task 4 of 4 did not start: local worker process \d+ was "
                                                r"killed by SIGKILL"):
            list(ex.map(_square, range(4)))
        monkeypatch.undo()
        assert list(ex.map(_square, range(4))) == [0, 1, 4, 9]
