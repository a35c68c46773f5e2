"""Where batch work runs: in this process, in local worker processes, or on a Ray cluster.

Scene builds, Geo-QA builds and scoring hand their work to an executor as a list of independent tasks
(``fn(task)``, both picklable) and get the results back in task order, so the output never depends on the
executor or the number of workers:

* ``LocalExecutor(workers=1)``: in this process;
* ``LocalExecutor(workers=N)``: N worker processes that stay alive across calls (``close()`` or a ``with``
  block ends them); with ``affinity=True`` task ``i`` of a call goes to worker ``i % N``, so a worker sees
  the same tasks again on the next call over the same inputs and its in-process caches (the scorer's
  per-scene memo) stay warm; without it, tasks go to whichever worker is free (uneven tasks). Where
  workers start by fork, :meth:`LocalExecutor.forks_next_map` tells a caller that the next ``map`` starts
  them, so inputs it holds in a module global beforehand reach the workers without being pickled; with
  ``caller_share=True`` the calling process is one of the N: it runs tasks ``i % N == 0`` itself beside
  N - 1 worker processes;
* ``RayExecutor(address=None)``: one Ray task per task, on the cluster at ``address`` (``"auto"``, a
  ``ray://`` URL) or on a local Ray instance started for it. Ray is an optional extra:
  ``pip install "geovla-core[ray]"``.

``get_executor("local" | "ray", workers=...)`` builds one by name (the CLI's ``--executor``).
"""

from __future__ import annotations

import gc
import multiprocessing
import os
import signal
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from .errors import GeovlaError

EXECUTORS = ("local", "ray")


class ExecutorError(GeovlaError):
    """An executor that cannot run (an unknown name, Ray not installed or not reachable)."""


class Executor:
    """``map(fn, tasks)`` -> results in task order; ``close()`` frees what the executor holds."""

    name = "executor"

    def map(self, fn: Callable[[Any], Any], tasks: Sequence[Any],
            here: Callable[[Any], Any] | None = None) -> Iterator[Any]:
        """``fn(task)`` for every task, in task order. ``here``: a function giving the same result as ``fn``
        that an executor may call instead for a task it runs in this process (one that runs none ignores it)."""
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _mp_context():
    # fork starts workers in milliseconds and shares the imported modules; spawn where fork is unsafe
    return multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")


def _worker_start() -> None:
    # a forked worker inherits every object of the parent; frozen, they are left out of its garbage
    # collections (which otherwise walk them all and copy their pages): ~15 % less CPU per scored scene
    gc.freeze()


class LocalExecutor(Executor):
    """In process (``workers=1``) or on ``workers`` persistent processes with task affinity.

    ``caller_share``: this process takes one worker's share (tasks ``i % workers == 0``) and only
    ``workers - 1`` processes are started. The caller is already warm and its memory is its own, while a
    forked worker pays copy-on-write faults on everything it writes; it runs its tasks while the workers run
    theirs: the iterator ``map`` returns runs this process's tasks as it is consumed, in task order."""

    name = "local"

    def __init__(self, workers: int = 1, affinity: bool = False, caller_share: bool = False):
        if int(workers) < 1:
            raise ExecutorError(f"workers must be >= 1, got {workers}")
        self.workers = int(workers)
        self.affinity = affinity
        self.caller_share = caller_share
        self._pools: list[ProcessPoolExecutor] = []
        self._pid = os.getpid()
        self.generation = 0  # counts the starts of worker processes: a caller can tell they are the same ones

    @property
    def processes(self) -> int:
        """Worker processes this executor starts (``workers`` less the caller's share)."""
        return self.workers - 1 if self.caller_share else self.workers

    def _ensure_pools(self) -> list[ProcessPoolExecutor]:
        if self._pools and self._pid != os.getpid():  # inherited through a fork: not ours to use
            self._pools = []
        if any(getattr(p, "_broken", False) for p in self._pools):  # a worker died in an earlier call
            self.close()
        if not self._pools:
            self._pid = os.getpid()
            self.generation += 1
            ctx = _mp_context()
            if self.affinity:
                self._pools = [ProcessPoolExecutor(max_workers=1, mp_context=ctx, initializer=_worker_start)
                               for _ in range(self.processes)]
            else:
                self._pools = [ProcessPoolExecutor(max_workers=self.processes, mp_context=ctx,
                                                   initializer=_worker_start)]
        return self._pools

    def _pool_of(self, i: int, pools: list[ProcessPoolExecutor]) -> ProcessPoolExecutor | None:
        """The pool that runs task ``i``; None: this process runs it (``caller_share``)."""
        if not self.caller_share:
            return pools[i % len(pools)]
        slot = i % self.workers
        return None if slot == 0 else pools[(slot - 1) % len(pools)]

    def forks_next_map(self, n_tasks: int) -> bool:
        """Whether ``map`` over ``n_tasks`` tasks starts new worker processes by fork (none are running):
        they are forked at the first submit, so they inherit whatever this process holds at that moment."""
        running = bool(self._pools) and self._pid == os.getpid()
        return (self.workers > 1 and n_tasks > 1 and not running
                and _mp_context().get_start_method() == "fork")

    def worker_pids(self) -> list[int]:
        """Process ids of the running worker processes (none before the first ``map`` that needs them)."""
        if self._pid != os.getpid():
            return []
        return [pid for p in self._pools for pid in (getattr(p, "_processes", None) or {})]

    def map(self, fn: Callable[[Any], Any], tasks: Sequence[Any],
            here: Callable[[Any], Any] | None = None) -> Iterator[Any]:
        """``fn(task)`` for every task, in task order; ``here``: the function for the tasks this process
        runs itself (in process, or its share with ``caller_share``), by default ``fn``."""
        tasks = list(tasks)
        here = here or fn
        if self.workers == 1 or len(tasks) <= 1:
            return (here(t) for t in tasks)
        pools = self._ensure_pools()
        futures: dict[int, Future] = {}
        for i, t in enumerate(tasks):
            pool = self._pool_of(i, pools)
            if pool is None:
                continue
            try:
                futures[i] = pool.submit(fn, t)
            except BrokenProcessPool:  # a worker was killed while the later tasks were still being queued
                for f in futures.values():
                    f.cancel()
                raise ExecutorError(f"task {i + 1} of {len(tasks)} did not start: {_dead_workers(pools)}") from None
        return _in_order(futures, [lambda t=t: here(t) for t in tasks], pools)

    def close(self) -> None:
        pools, self._pools = self._pools, []
        if self._pid == os.getpid():
            for p in pools:
                p.shutdown(wait=True, cancel_futures=True)

    def __del__(self) -> None:  # an executor dropped without close() must not leave processes behind
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass


def _in_order(futures: dict[int, Future], run_here: list[Callable[[], Any]],
              pools: Sequence[ProcessPoolExecutor]) -> Iterator[Any]:
    """Results in task order: task ``i``'s future, or ``run_here[i]()`` for a task without one. While a
    worker's result is still pending, this process runs its next own task ahead of order instead of waiting."""
    n = len(run_here)
    own = deque(i for i in range(n) if i not in futures)
    ahead: dict[int, Any] = {}
    try:
        for i in range(n):
            f = futures.get(i)
            if f is None:
                if i not in ahead:
                    own.popleft()  # task i itself: this process's earlier tasks have all run
                    ahead[i] = run_here[i]()
                yield ahead.pop(i)
                continue
            while own and not f.done():
                j = own.popleft()
                ahead[j] = run_here[j]()
            try:
                result = f.result()
            except BrokenProcessPool:  # a worker killed from outside (SIGKILL, the out-of-memory killer)
                raise ExecutorError(f"task {i + 1} of {n} did not finish: {_dead_workers(pools)}") from None
            yield result
    finally:
        for f in futures.values():
            f.cancel()


def _exit_code(proc, deadline: float) -> int | None:
    """``proc``'s exit code, waiting until ``deadline``. The pool's own thread joins the same process at
    the same time: whichever ``waitpid`` loses sees no child and reads None for a moment, until the
    winner has stored the code on the shared handle, so poll instead of trusting one ``join``."""
    while True:
        proc.join(max(0.0, min(0.05, deadline - time.monotonic())))
        if proc.exitcode is not None or time.monotonic() >= deadline:
            return proc.exitcode


def _dead_workers(pools: Sequence[ProcessPoolExecutor], wait_s: float = 30.0) -> str:
    """Which worker processes of the broken pools ended and how; the pool itself ends the others with SIGTERM.

    Only a broken pool's processes are waited for (all of them are ending; a healthy pool's workers, with
    ``affinity``, are alive and would only run out the wait). The wait is long because a dead process's exit
    code is there at once, but on a loaded machine the pool's thread that won the ``waitpid`` race may be
    descheduled for seconds before it stores the code (see ``_exit_code``)."""
    deadline = time.monotonic() + wait_s
    deaths = []
    for pool in pools:
        if not getattr(pool, "_broken", False):
            continue
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            code = _exit_code(proc, deadline)
            if code is None or code == 0 or code == -signal.SIGTERM:
                continue
            if code < 0:
                name = signal.Signals(-code).name if -code in signal.valid_signals() else f"signal {-code}"
                how = f"was killed by {name}" + (" (out of memory, or killed from outside)" if -code == signal.SIGKILL else "")
            else:
                how = f"exited with status {code}"
            deaths.append(f"local worker process {proc.pid} {how}")
    return "; ".join(deaths) or "a local worker process ended abruptly (out of memory, or killed from outside)"


class RayExecutor(Executor):
    """One Ray task per task; ``address`` as ``ray.init`` takes it (None: a local instance).

    ``ray.init`` is called only when Ray is not initialised yet, and ``close()`` shuts down only an
    instance this executor started.
    """

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None):
        try:
            import ray
        except ImportError:
            raise ExecutorError('the ray executor needs Ray: pip install "geovla-core[ray]"') from None
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address is None and num_cpus is not None:
                kwargs["num_cpus"] = int(num_cpus)
            try:
                ray.init(address=address, **kwargs)
            except Exception as exc:  # noqa: BLE001 - any connection problem becomes one clear line
                raise ExecutorError(f"could not start or reach Ray at {address or 'a local instance'}: {exc}") from None
            self._started = True
        self._remote: dict[Callable, Any] = {}

    def map(self, fn: Callable[[Any], Any], tasks: Sequence[Any],
            here: Callable[[Any], Any] | None = None) -> Iterator[Any]:
        """Every task on the cluster (``here`` is not used: no task runs in this process)."""
        remote = self._remote.get(fn)
        if remote is None:
            remote = self._remote[fn] = self._ray.remote(fn)
        refs = [remote.remote(t) for t in tasks]
        return (self._ray.get(r) for r in refs)

    def close(self) -> None:
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
        self._started = False


def get_executor(name: str = "local", workers: int = 1, address: str | None = None,
                 affinity: bool = False) -> Executor:
    """An executor by name: ``local`` (``workers`` processes) or ``ray`` (``address``: a cluster, else
    ``RAY_ADDRESS`` or a local instance with ``workers`` CPUs)."""
    if name == "local":
        return LocalExecutor(workers, affinity=affinity)
    if name == "ray":
        return RayExecutor(address=address, num_cpus=workers if address is None and workers > 1 else None)
    raise ExecutorError(f"unknown executor {name!r}; choose one of {', '.join(EXECUTORS)}")


def run_all(executor: Executor, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> list[Any]:
    return list(executor.map(fn, list(tasks)))
