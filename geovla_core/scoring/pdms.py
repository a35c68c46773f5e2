"""The NAVSIM v1.1 PDM score over a set of scenes: ``PDMScorer().score(scenes, predictions)``.

Per scene, as ``navsim.evaluate.pdm_score``: the reference proposal (the scene's reference trajectory, or
the built-in PDM-Closed, :mod:`.reference_planner`) and the agent's proposal are simulated and scored together;
``PDMS_i = NC * DAC * (5 EP + 5 TTC + 2 C) / 12`` and the benchmark PDMS is the mean of the per-scene
scores. A scene that cannot be scored (no prediction, a malformed trajectory, an error while scoring) is
counted invalid with its reason and left out of the means; predictions for unknown scene tokens are an error.

Speed: scenes are scored in chunks; the proposals of a whole chunk are simulated in one batch, the
reference work of each scene is cached (in memory and optionally on disk, :mod:`.cache`), and with
``workers > 1`` this process and ``workers - 1`` persistent worker processes share the chunks (or Ray runs
them, :mod:`geovla_core.executors`).
"""

from __future__ import annotations

import contextlib
import functools
import gc
import itertools
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..executors import Executor, LocalExecutor, get_executor
from .cache import ReferenceCache, scene_fingerprint
from .constants import ReferencePlannerConfig
from .engine import PreparedScene, ProposalMetrics, aggregate_arrays, metrics_of_scenes
from .errors import PredictionError, ScoringError
from .predictions import as_trajectory
from .reference_planner import plan_references
from .results import PDMSResult, SceneScore
from .scene import ScoringScene
from .simulation import simulate
from .trajectory import agent_proposal_states_many, reference_proposal_states, reference_proposal_states_many

_MEMO_SIZE = 1024
_REF_FIELDS = ("nc", "dac", "ddc", "ttc", "comfort", "progress_raw", "collision_step", "ttc_step")


def _finite_or_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _reference_to_arrays(m: ProposalMetrics, inputs: np.ndarray) -> dict[str, np.ndarray]:
    out = {k: np.asarray(getattr(m, k), dtype=np.float64) for k in _REF_FIELDS}
    out.update(states=m.states, inputs=inputs, comfort_terms=m.comfort_terms, ego_areas=m.ego_areas)
    return out


def _reference_from_arrays(a: Mapping[str, np.ndarray]) -> ProposalMetrics:
    return ProposalMetrics(states=a["states"], comfort_terms=a["comfort_terms"].astype(bool),
                           ego_areas=a["ego_areas"].astype(bool), contacts=[[]],
                           **{k: a[k] for k in _REF_FIELDS})


def _scene_scores(tokens: list[str], refs: list[ProposalMetrics], agents: list[ProposalMetrics]) -> list[SceneScore]:
    """The SceneScore of each scene from its reference's metrics (one proposal) and metrics whose last
    proposal is the agent's, the two aggregated together per scene as NAVSIM does, all scenes in one batch
    of ``(scenes, 2)`` arrays."""
    def pairs(name: str) -> np.ndarray:  # (scenes, 2): reference, agent
        return np.array([(getattr(r, name)[0], getattr(a, name)[-1]) for r, a in zip(refs, agents)], dtype=np.float64)

    nc, dac, ddc, ttc, comfort, progress = (pairs(k) for k in ("nc", "dac", "ddc", "ttc", "comfort", "progress_raw"))
    agg = aggregate_arrays(nc, dac, progress, ttc, comfort, ddc)
    # Python floats of every value at once (tolist), rather than a float() per value and scene
    nc, dac, ddc, ttc, comfort, progress, ep, score = (
        a.tolist() for a in (nc, dac, ddc, ttc, comfort, progress, agg.ep, agg.score))
    out = []
    for i, (token, a) in enumerate(zip(tokens, agents)):
        out.append(SceneScore(
            token=token, valid=True, nc=nc[i][1], dac=dac[i][1], ddc=ddc[i][1], ttc=ttc[i][1],
            comfort=comfort[i][1], ep=ep[i][1], score=score[i][1],
            details={
                "progress_raw": progress[i][1],
                "reference_progress_raw": progress[i][0],
                "reference": {"nc": nc[i][0], "dac": dac[i][0], "ttc": ttc[i][0], "comfort": comfort[i][0],
                              "ep": ep[i][0], "score": score[i][0]},
                "collision_step": _finite_or_none(a.collision_step[-1]),
                "ttc_step": _finite_or_none(a.ttc_step[-1]),
                "comfort_terms": a.comfort_terms[-1].tolist(),
                "contacts": a.contacts[-1],
                "simulated_states": a.states[-1].copy(),  # not a view keeping the chunk's states alive
            },
        ))
    return out


@dataclass
class _Job:
    scene: ScoringScene
    prediction: Any  # raw prediction, or None when missing


def _simulate_batch(rows: list[np.ndarray], sizes: list[int], inits: list[np.ndarray]) -> np.ndarray:
    """Simulate the ``(41, 11)`` proposal ``rows`` of many scenes in one batch, ``sizes[i]`` consecutive rows
    starting from ``inits[i]``: ``(len(rows), 41, 11)`` states."""
    with np.errstate(all="ignore"):  # a diverging proposal is caught per scene below, not warned about
        return simulate(np.stack(rows), np.repeat(np.stack(inits), sizes, axis=0))


def _isolated(fn, keys: list, fail) -> dict:
    """``fn(keys) -> {key: result}`` run as one batch; when the batch raises, it is split in halves until
    the failing keys are found, so one bad scene costs exactly itself (``fail(key, exc)``), whatever the
    chunk size. Rows of a batch are independent, so the results do not depend on how it was split."""
    if not keys:
        return {}
    try:
        return fn(keys)
    except Exception as exc:  # noqa: BLE001 - a scene that cannot be scored is counted, never dropped
        if len(keys) == 1:
            fail(keys[0], exc)
            return {}
        mid = len(keys) // 2
        out = _isolated(fn, keys[:mid], fail)
        out.update(_isolated(fn, keys[mid:], fail))
        return out


def _recall(memo: dict, scene: ScoringScene) -> tuple:
    """``(prepared, reference metrics, fingerprint)`` remembered for this scene's token if the scene is the
    same (the same object, or equal content by fingerprint, computed only when there is an entry)."""
    entry = memo.get(scene.token)
    if entry is None:
        return None, None, None
    prepared, ref, fp = entry
    if prepared.scene is scene:
        return prepared, ref, fp
    fp_new = scene_fingerprint(scene)
    if fp is None:
        fp = scene_fingerprint(prepared.scene)
    return (prepared, ref, fp) if fp == fp_new else (None, None, fp_new)


def _check_finite(states: np.ndarray, what: str) -> None:
    if not np.isfinite(states).all():
        raise ScoringError(f"simulation of the {what} diverged (non-finite states; are the poses absurdly large?)")


def _plan_references(prepared: list[PreparedScene], planner: ReferencePlannerConfig) -> list[np.ndarray]:
    """PDM-Closed references for scenes without one, planned together (:func:`.plan_references`), as
    proposal states."""
    return [reference_proposal_states(p.scene.ego, poses) for p, poses in zip(prepared, plan_references(prepared, planner))]


def score_chunk(jobs: Sequence[_Job], cache_dir: str | None = None,
                planner: ReferencePlannerConfig | None = None,
                memo: dict | None = None) -> list[SceneScore]:
    """Score a chunk of scenes; every stage runs as one batch across the chunk's scenes, and a failing
    batch is split until the failing scenes are found (each of them, and only them, counted invalid)."""
    planner = planner or ReferencePlannerConfig()
    cache = ReferenceCache(cache_dir) if cache_dir else None
    memo = {} if memo is None else memo
    results: dict[int, SceneScore] = {}

    def fail(k: int, exc: Exception) -> None:
        reason = str(exc) if isinstance(exc, (PredictionError, ScoringError)) else f"{type(exc).__name__}: {exc}"
        results[k] = SceneScore.invalid(jobs[k].scene.token, reason)

    # 1. predictions -> proposal states; prepared scenes and cached references (batched over the chunk)
    parsed: dict[int, tuple] = {}  # k -> (trajectory, remembered prepared scene or None, reference, fingerprint)
    for k, job in enumerate(jobs):
        token = job.scene.token
        if job.prediction is None:
            results[k] = SceneScore.invalid(token, "no prediction for this scene")
            continue
        try:
            traj = as_trajectory(job.prediction, where=f"prediction for {token}")
            prepared, ref, fp = _recall(memo, job.scene)
            if fp is None and cache is not None:
                fp = scene_fingerprint(job.scene)
            parsed[k] = (traj, prepared, ref, fp)
        except Exception as exc:  # noqa: BLE001 - a scene that cannot be scored is counted, never dropped
            fail(k, exc)

    def prepare(ks: list[int]) -> dict[int, tuple]:
        proposals = agent_proposal_states_many([jobs[k].scene.ego for k in ks], [parsed[k][0].poses for k in ks],
                                               [parsed[k][0].interval_s for k in ks])
        new = [k for k in ks if parsed[k][1] is None]
        built = dict(zip(new, PreparedScene.build_many([jobs[k].scene for k in new])))
        return {k: (built[k] if k in built else parsed[k][1], p) for k, p in zip(ks, proposals)}

    live: dict[int, tuple] = {}  # k -> (fingerprint, prepared, reference metrics or None, agent proposal)
    for k, (prepared, proposal) in _isolated(prepare, list(parsed), fail).items():
        _, _, ref, fp = parsed[k]
        try:
            if ref is None and cache is not None:
                cached = cache.get(jobs[k].scene.token, fp)
                ref = _reference_from_arrays(cached) if cached is not None else None
            live[k] = (fp, prepared, ref, proposal)
        except Exception as exc:  # noqa: BLE001
            fail(k, exc)
    live = dict(sorted(live.items()))

    # 2. reference inputs for scenes without a cached reference (given, or planned in one batch)
    given = [k for k, (_, p, ref, _) in live.items() if ref is None and p.scene.reference_trajectory is not None]
    to_plan = [k for k, (_, p, ref, _) in live.items() if ref is None and p.scene.reference_trajectory is None]
    ref_inputs: dict[int, np.ndarray] = _isolated(
        lambda ks: dict(zip(ks, reference_proposal_states_many([live[k][1].scene.ego for k in ks],
                                                               [live[k][1].scene.reference_trajectory for k in ks],
                                                               [live[k][1].scene.reference_time_us for k in ks]))),
        given, fail)
    for k in given:
        if k not in ref_inputs:
            live.pop(k)
    planned = _isolated(lambda ks: dict(zip(ks, _plan_references([live[k][1] for k in ks], planner))),
                        to_plan, fail)
    ref_inputs.update(planned)
    for k in to_plan:
        if k not in planned:
            live.pop(k)

    # 3. one batch: every agent proposal and every reference still to simulate, [reference, agent] per scene
    def simulate_scenes(ks: list[int]) -> dict[int, np.ndarray]:
        rows = [r for k in ks for r in ((ref_inputs[k], live[k][3]) if k in ref_inputs else (live[k][3],))]
        sizes = [1 + (k in ref_inputs) for k in ks]  # [reference, agent], or the agent alone
        flat = _simulate_batch(rows, sizes, [live[k][1].initial_state for k in ks])
        sim = dict(zip(ks, np.split(flat, np.cumsum(sizes)[:-1])))
        if not np.isfinite(flat).all():
            for k in ks:  # the first diverged scene, named (the batch is then split until it is alone)
                _check_finite(sim[k][-1], "predicted trajectory")
                _check_finite(sim[k][:-1], "reference trajectory")
        return sim

    order = list(live)
    states = _isolated(simulate_scenes, order, fail)

    # 4. metrics of all scenes in one batch, then aggregation per scene
    def metrics(ks: list[int]) -> dict[int, ProposalMetrics]:
        return dict(zip(ks, metrics_of_scenes([live[k][1] for k in ks], [states[k] for k in ks])))

    order = [k for k in order if k in states]
    with np.errstate(all="ignore"):
        computed = _isolated(metrics, order, fail)
    pairs: dict[int, tuple[ProposalMetrics, ProposalMetrics]] = {}  # k -> (reference, metrics ending with the agent)
    for k in order:
        if k not in computed:
            continue
        fp, prepared, ref, _ = live[k]
        token = jobs[k].scene.token
        try:
            m = computed[k]
            if ref is None:  # computed with the agent's proposal: [reference, agent]
                ref = m.take([0])
                if cache is not None:
                    cache.put(token, fp, _reference_to_arrays(ref, ref_inputs[k]))
            memo.pop(token, None)
            memo[token] = (prepared, ref, fp)
            while len(memo) > _MEMO_SIZE:  # bounded: drop the oldest prepared scene
                memo.pop(next(iter(memo)))
            pairs[k] = (ref, m)
        except Exception as exc:  # noqa: BLE001
            fail(k, exc)
    results.update(_isolated(lambda ks: dict(zip(ks, _scene_scores([jobs[k].scene.token for k in ks],
                                                                   [pairs[k][0] for k in ks],
                                                                   [pairs[k][1] for k in ks]))),
                             list(pairs), fail))
    return [results[k] for k in sorted(results)]


_WORKER_MEMOS: dict[str, dict] = {}  # per worker process, one memo per reference-planner config
# the jobs of score() calls whose worker processes are forked during the call: the workers inherit them and
# get (call, start, stop) slices instead of pickled scenes
_INHERITED: dict[int, list[_Job]] = {}
_CALLS = itertools.count()


@dataclass(frozen=True)
class _Inherited:
    call: int
    start: int
    stop: int


_SCORING_THREAD: dict[int, ThreadPoolExecutor] = {}  # per worker process (keyed by pid: not one inherited by fork)


def _on_scoring_thread(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)`` on this process's one scoring thread. A forked worker's main thread allocates
    from the heap it inherited, whose free chunks lie scattered over pages shared with the parent until
    written, so nearly every page it touches costs a copy-on-write fault (2-3x the faults of a warm process,
    more the larger the parent); a thread of its own allocates from a fresh malloc arena of its own, densely."""
    pool = _SCORING_THREAD.get(os.getpid())
    if pool is None:
        _SCORING_THREAD.clear()
        pool = _SCORING_THREAD[os.getpid()] = ThreadPoolExecutor(max_workers=1, thread_name_prefix="geovla-pdms")
    return pool.submit(fn, *args, **kwargs).result()


def _score_here(args: tuple, memo: dict) -> list[SceneScore]:
    """A chunk the scoring process runs itself (its share beside the workers), with the scorer's memo."""
    chunk, _, cache_dir, planner, keep_states = args
    jobs = _INHERITED[chunk.call][chunk.start:chunk.stop] if isinstance(chunk, _Inherited) else chunk
    return _score_on_thread(jobs, cache_dir, planner, keep_states, memo)


def _score_on_thread(jobs: list[_Job], cache_dir: str | None, planner: ReferencePlannerConfig, keep_states: bool,
                     memo: dict) -> list[SceneScore]:
    """:func:`score_chunk` of a share's chunk on this process's scoring thread, as a worker and this process
    both run it."""
    return _without_states(_on_scoring_thread(score_chunk, jobs, cache_dir, planner, memo=memo), keep_states)


def _without_states(out: list[SceneScore], keep_states: bool) -> list[SceneScore]:
    if not keep_states:  # do not keep (or ship) what the caller drops
        for s in out:
            s.details.pop("simulated_states", None)
    return out


def _worker_jobs(chunk: _Inherited | list[_Job], predictions: list | None) -> list[_Job]:
    """A worker's jobs: shipped, or inherited at the fork (with this call's ``predictions`` where given)."""
    if not isinstance(chunk, _Inherited):  # other scenes: those inherited at the fork are no longer needed
        _INHERITED.clear()
        return chunk
    jobs = _INHERITED[chunk.call][chunk.start:chunk.stop]
    return jobs if predictions is None else [_Job(j.scene, p) for j, p in zip(jobs, predictions)]


def _worker(args: tuple) -> list[SceneScore]:
    chunk, predictions, cache_dir, planner, keep_states = args
    jobs = _worker_jobs(chunk, predictions)
    return _score_on_thread(jobs, cache_dir, planner, keep_states, _WORKER_MEMOS.setdefault(repr(planner), {}))


@contextlib.contextmanager
def _existing_objects_frozen():
    """Leave the objects that exist when a ``score()`` call starts (the loaded scenes, the caller's data) out
    of the garbage collections the call triggers: a full collection walks every tracked object (with many
    scenes loaded, a sizeable share of scoring them), and scoring makes no garbage of them. Not where objects
    are frozen already (a forked worker): ``gc.unfreeze()`` would undo that freeze too."""
    if gc.get_freeze_count():
        yield
        return
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


class PDMScorer:
    """NAVSIM v1.1 PDMS. ``workers``: processes (1 = in process); ``cache_dir``: on-disk reference cache
    for this dataset; ``chunk_size``: scenes simulated per batch; ``progress``: show a tqdm bar;
    ``executor``: ``"local"`` (default), ``"ray"`` or an :class:`~geovla_core.executors.Executor`.

    With the local executor, ``workers=N`` is this process and N - 1 worker processes: this process scores
    one share of the chunks itself. Worker processes start on the first ``score()`` that needs them and stay
    alive (with their per-scene memo) until :meth:`close` or the end of a ``with`` block; chunk ``i`` always
    goes to the same process. A hard crash while this process scores its share (a segfault in a native
    library, the out-of-memory killer) ends this process, as with ``workers=1``; one in a worker process is
    one :class:`~geovla_core.executors.ExecutorError`. A scorer is not meant to be shared between threads.
    """

    name = "pdms"

    def __init__(self, workers: int = 1, cache_dir: str | os.PathLike | None = None, chunk_size: int = 128,
                 progress: bool = False, planner: ReferencePlannerConfig | None = None, keep_states: bool = False,
                 executor: str | Executor | None = None):
        if int(workers) < 1 or int(chunk_size) < 1:
            raise ScoringError(f"workers and chunk_size must be >= 1, got {workers}, {chunk_size}")
        self.workers = int(workers)
        self.cache_dir = str(cache_dir) if cache_dir is not None else None
        self.chunk_size = int(chunk_size)
        self.progress = progress
        self.planner = planner or ReferencePlannerConfig()
        self.keep_states = keep_states
        self._memos: dict[str, dict] = {}  # one per reference-planner config, as in the workers
        self._forked: tuple | None = None  # (executor generation, call, scenes) the running workers inherited
        self._owns_executor = not isinstance(executor, Executor)
        self._executor_spec = executor
        self._executor: Executor | None = executor if isinstance(executor, Executor) else None
        if isinstance(executor, str) and executor != "local":
            self._executor = get_executor(executor, self.workers, affinity=True)

    @property
    def _memo(self) -> dict:
        """This process's per-scene memo for the current ``planner`` (keyed like the workers' memos, so a
        changed ``planner`` replans in every process alike)."""
        return self._memos.setdefault(repr(self.planner), {})

    @property
    def executor(self) -> Executor:
        if self._executor is None:
            self._executor = LocalExecutor(self.workers, affinity=True, caller_share=True)
        return self._executor

    def close(self) -> None:
        """Stop the worker processes (a later ``score()`` starts new ones)."""
        self._forked = None
        if self._owns_executor and self._executor is not None:
            self._executor.close()
            if self._executor_spec is None or self._executor_spec == "local":
                self._executor = None

    def __enter__(self) -> PDMScorer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def score(self, scenes: Iterable[ScoringScene] | Mapping[str, ScoringScene],
              predictions: Mapping[str, Any]) -> PDMSResult:
        """Score every scene with ``predictions[token]`` (a Trajectory, a ``{"poses", "interval_length"}``
        mapping or an ``(n, 3)`` array); scenes without a prediction are counted invalid."""
        scene_list = list(scenes.values()) if isinstance(scenes, Mapping) else list(scenes)
        tokens = [s.token for s in scene_list]
        if len(set(tokens)) != len(tokens):
            dup = sorted({t for t in tokens if tokens.count(t) > 1})
            raise ScoringError(f"duplicate scene tokens: {dup[:5]}")
        unknown = sorted(set(predictions) - set(tokens))
        if unknown:
            raise PredictionError(f"{len(unknown)} prediction(s) name unknown scene tokens, e.g. {unknown[:5]}")
        jobs = [_Job(s, predictions.get(s.token)) for s in scene_list]
        bar = _progress(len(jobs), self.progress)
        try:
            with _existing_objects_frozen():
                out = self._score_jobs(jobs, bar)
        finally:  # a failed call (a killed worker) must not leave a half-drawn bar
            bar.close()
        return PDMSResult(_without_states(out, self.keep_states))

    def _score_jobs(self, jobs: list[_Job], bar) -> list[SceneScore]:
        out: list[SceneScore] = []
        ex = self.executor
        in_process = isinstance(ex, LocalExecutor) and (ex.workers == 1 or _work(jobs) <= self.chunk_size)
        if in_process:
            for i in range(0, len(jobs), self.chunk_size):
                chunk = jobs[i:i + self.chunk_size]
                out.extend(score_chunk(chunk, self.cache_dir, self.planner, memo=self._memo))
                bar.update(len(chunk))
            return out
        bounds = _balanced_chunks(len(jobs), self.chunk_size, getattr(ex, "workers", 1))
        call, reuse = self._inherited_call(ex, jobs, len(bounds))
        if call is not None:
            _INHERITED[call] = jobs  # forking workers inherit the scenes; this process's share reads them here
        chunks = [_Inherited(call, a, b) if call is not None else jobs[a:b] for a, b in bounds]
        tasks = [(c, [j.prediction for j in jobs[a:b]] if reuse else None, self.cache_dir, self.planner,
                  self.keep_states) for c, (a, b) in zip(chunks, bounds)]
        try:
            results = ex.map(_worker, tasks, here=functools.partial(_score_here, memo=self._memo))
            # what the workers now hold: shipped chunks make them drop what they inherited
            self._forked = None if call is None else (ex.generation, call, [j.scene for j in jobs])
            for res in results:
                out.extend(res)
                bar.update(len(res))
        finally:
            _INHERITED.pop(call, None)
        return out

    def _inherited_call(self, ex: Executor, jobs: list[_Job], n_chunks: int) -> tuple[int | None, bool]:
        """``(call, reuse)``: the call whose jobs the workers hold from their fork, or None (ship the chunks).
        A new call where this call forks them; the fork's call again (``reuse``: only this call's predictions
        are shipped) where the workers that forked then are still running and these are the very scene
        objects they inherited, as when the same scenes are scored again with new predictions."""
        if not isinstance(ex, LocalExecutor):
            return None, False
        if ex.forks_next_map(n_chunks):
            return next(_CALLS), False
        if not self._owns_executor:  # a caller's executor: other users may have had its workers drop them
            return None, False
        generation, call, scenes = self._forked or (None, None, [])
        same = (generation == ex.generation and len(scenes) == len(jobs)
                and all(a is j.scene for a, j in zip(scenes, jobs)))
        return (call, True) if same else (None, False)

    def score_scene(self, scene: ScoringScene, prediction: Any) -> SceneScore:
        """One scene (in process)."""
        return score_chunk([_Job(scene, prediction)], self.cache_dir, self.planner, memo=self._memo)[0]


# a scene without a reference (PDM-Closed planned first) costs about ten given-reference scenes: a batch of
# them worth more than one chunk of those is worth the workers' start
_COLD_WEIGHT = 8


def _work(jobs: Sequence[_Job]) -> int:
    """The jobs' work in given-reference scenes (the unit of ``chunk_size`` for running in process)."""
    return sum(_COLD_WEIGHT if j.scene.reference_trajectory is None else 1 for j in jobs)


def _balanced_chunks(n: int, chunk_size: int, workers: int) -> list[tuple[int, int]]:
    """``(start, stop)`` of chunks of at most ``chunk_size`` jobs, as many as a multiple of ``workers`` and of
    equal size (within one), so every worker gets the same amount of work and none waits for a short tail."""
    per = -(-n // max(chunk_size, 1))
    k = max(workers, -(-per // workers) * workers)
    edges = [round(i * n / k) for i in range(k + 1)]
    return [(a, b) for a, b in zip(edges, edges[1:]) if b > a]


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, enabled: bool):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="scene", desc="pdms")
