"""``LocalExecutor(caller_share=True)``: the calling process runs one worker's share (tasks ``i % N == 0``)
itself, with its own function, beside N - 1 worker processes; results stay in task order, the assignment
stays the same across calls, and a killed worker or a failing task is still one clear error."""

from __future__ import annotations

import os
import signal

import pytest

from geovla_core.executors import ExecutorError, LocalExecutor


def _pid_and_square(x: int) -> tuple[str, int, int]:
    return "worker", os.getpid(), x * x


def _here(x: int) -> tuple[str, int, int]:
    return "here", os.getpid(), x * x


def _sigkill_on_one(x: int) -> int:
    if x == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    return x


@pytest.mark.parametrize("workers", [2, 3])
def test_the_caller_takes_one_share_and_keeps_it_across_calls(workers):
    with LocalExecutor(workers, affinity=True, caller_share=True) as ex:
        first = list(ex.map(_pid_and_square, range(7), here=_here))
        second = list(ex.map(_pid_and_square, range(7), here=_here))
        assert len(ex.worker_pids()) == workers - 1
    assert [v for _, _, v in first] == [x * x for x in range(7)]
    for i, (who, pid, _) in enumerate(first):
        assert (who, pid == os.getpid()) == (("here", True) if i % workers == 0 else ("worker", False))
    by_slot = {i % workers: pid for i, (_, pid, _) in enumerate(first)}
    assert all(pid == by_slot[i % workers] for i, (_, pid, _) in enumerate(first))  # task i -> process i % N
    assert len(set(by_slot.values())) == workers
    assert second == first  # the same processes, the same assignment


def test_without_a_here_function_the_caller_runs_fn():
    with LocalExecutor(2, affinity=True, caller_share=True) as ex:
        got = list(ex.map(_pid_and_square, range(4)))
    assert [pid == os.getpid() for _, pid, _ in got] == [True, False, True, False]


def _wait_for_flag(task: tuple[int, str]) -> tuple[int, bool]:
    """Worker task 1 waits (up to 60 s) for the caller to start its task 2, which writes the flag."""
    import time

    x, flag = task
    end = time.monotonic() + 60
    while x == 1 and not os.path.exists(flag) and time.monotonic() < end:
        time.sleep(0.01)
    return x, os.path.exists(flag)


def test_the_caller_works_ahead_while_a_worker_is_busy(tmp_path):
    flag = str(tmp_path / "caller-started-task-2")

    def here(task):
        x, _ = task
        if x == 2:
            open(flag, "w").close()
        return x, True

    with LocalExecutor(2, affinity=True, caller_share=True) as ex:
        got = list(ex.map(_wait_for_flag, [(x, flag) for x in range(4)], here=here))
    assert [x for x, _ in got] == [0, 1, 2, 3]
    assert got[1] == (1, True)  # task 2 ran here while the worker's task 1 was pending, not after it


def test_a_killed_worker_beside_the_caller_is_one_executor_error_and_the_executor_starts_afresh():
    with LocalExecutor(2, affinity=True, caller_share=True) as ex:
        with pytest.raises(ExecutorError, match=r"^task 2 of 4 did not finish: local worker process \d+ was killed "
                                                r"by SIGKILL"):
            list(ex.map(_sigkill_on_one, range(4), here=lambda x: x))
        assert list(ex.map(_pid_and_square, range(4)))[3][2] == 9


def test_a_failing_task_in_the_callers_share_raises_in_the_caller():
    def here(x):
        if x == 2:
            raise ValueError("task 2 failed here")
        return x

    with LocalExecutor(2, affinity=True, caller_share=True) as ex, pytest.raises(ValueError, match="task 2 failed"):
        list(ex.map(_pid_and_square, range(4), here=here))
