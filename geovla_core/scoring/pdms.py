"""The NAVSIM v1.1 PDM score over a set of scenes: ``PDMScorer().score(scenes, predictions)``.

Per scene, as ``navsim.evaluate.pdm_score``: the reference proposal (the scene's reference trajectory, or
the built-in PDM-Closed-like planner) and the agent's proposal are simulated and scored together;
``PDMS_i = NC * DAC * (5 EP + 5 TTC + 2 C) / 12`` and the benchmark PDMS is the mean of the per-scene
scores. A scene that cannot be scored (no prediction, a malformed trajectory, an error while scoring) is
counted invalid with its reason and left out of the means; predictions for unknown scene tokens are an error.

Speed: scenes are scored in chunks; the proposals of a whole chunk are simulated in one batch, the
reference work of each scene is cached (in memory and optionally on disk, :mod:`.cache`), and chunks run
in a process pool when ``workers > 1``.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from .cache import ReferenceCache, scene_fingerprint
from .constants import ReferencePlannerConfig
from .engine import PreparedScene, ProposalMetrics, aggregate, evaluate_proposals, metrics_of_states
from .errors import PredictionError, ScoringError
from .predictions import as_trajectory
from .reference_planner import plan_reference
from .results import PDMSResult, SceneScore
from .scene import ScoringScene
from .simulation import simulate
from .trajectory import agent_proposal_states, reference_proposal_states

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


def reference_proposal(prepared: PreparedScene, planner: ReferencePlannerConfig) -> np.ndarray:
    """``(41, 11)`` proposal states of the scene's reference (given, or planned PDM-Closed-like)."""
    scene = prepared.scene
    if scene.reference_trajectory is not None:
        return reference_proposal_states(scene.ego, scene.reference_trajectory)

    def score_fn(proposals: np.ndarray) -> np.ndarray:
        return aggregate(evaluate_proposals(prepared, proposals)).score

    poses = plan_reference(prepared, score_fn, planner)
    return reference_proposal_states(scene.ego, poses)


def _scene_score(token: str, ref: ProposalMetrics, agent: ProposalMetrics) -> SceneScore:
    both = ProposalMetrics.concat([ref, agent])
    agg = aggregate(both)
    i = 1
    return SceneScore(
        token=token, valid=True, nc=float(both.nc[i]), dac=float(both.dac[i]), ddc=float(both.ddc[i]),
        ttc=float(both.ttc[i]), comfort=float(both.comfort[i]), ep=float(agg.ep[i]), score=float(agg.score[i]),
        details={
            "progress_raw": float(both.progress_raw[i]),
            "reference_progress_raw": float(both.progress_raw[0]),
            "reference": {"nc": float(both.nc[0]), "dac": float(both.dac[0]), "ttc": float(both.ttc[0]),
                          "comfort": float(both.comfort[0]), "ep": float(agg.ep[0]), "score": float(agg.score[0])},
            "collision_step": _finite_or_none(both.collision_step[i]),
            "ttc_step": _finite_or_none(both.ttc_step[i]),
            "comfort_terms": both.comfort_terms[i].tolist(),
            "contacts": both.contacts[i],
            "simulated_states": both.states[i],
        },
    )


@dataclass
class _Job:
    scene: ScoringScene
    prediction: Any  # raw prediction, or None when missing


def score_chunk(jobs: Sequence[_Job], cache_dir: str | None = None,
                planner: ReferencePlannerConfig = ReferencePlannerConfig(),
                memo: dict | None = None) -> list[SceneScore]:
    """Score a chunk of scenes, simulating all their agent proposals in one batch."""
    cache = ReferenceCache(cache_dir) if cache_dir else None
    memo = {} if memo is None else memo
    results: list[SceneScore | None] = [None] * len(jobs)
    pending = []  # (job index, prepared, reference metrics, agent proposal)
    for k, job in enumerate(jobs):
        token = job.scene.token
        if job.prediction is None:
            results[k] = SceneScore.invalid(token, "no prediction for this scene")
            continue
        try:
            traj = as_trajectory(job.prediction, where=f"prediction for {token}")
            fp = scene_fingerprint(job.scene)
            prepared, ref = memo.get(fp, (None, None))
            if prepared is None:
                prepared = PreparedScene.build(job.scene)
            if ref is None and cache is not None:
                cached = cache.get(token, fp)
                ref = _reference_from_arrays(cached) if cached is not None else None
            if ref is None:
                inputs = reference_proposal(prepared, planner)
                ref = metrics_of_states(prepared, simulate(inputs[None], prepared.initial_state))
                if cache is not None:
                    cache.put(token, fp, _reference_to_arrays(ref, inputs))
            memo[fp] = (prepared, ref)
            while len(memo) > _MEMO_SIZE:  # bounded: drop the oldest prepared scene
                memo.pop(next(iter(memo)))
            proposal = agent_proposal_states(job.scene.ego, traj.poses, traj.interval_s)
            pending.append((k, prepared, ref, proposal))
        except PredictionError as exc:
            results[k] = SceneScore.invalid(token, str(exc))
        except Exception as exc:  # noqa: BLE001 - a scene that cannot be scored is counted, never dropped
            results[k] = SceneScore.invalid(token, f"{type(exc).__name__}: {exc}")
    if pending:
        proposals = np.stack([p[3] for p in pending])
        inits = np.stack([p[1].initial_state for p in pending])
        try:
            simulated = simulate(proposals, inits)
        except Exception as exc:  # noqa: BLE001
            for k, *_ in pending:
                results[k] = SceneScore.invalid(jobs[k].scene.token, f"simulation failed: {type(exc).__name__}: {exc}")
            simulated = None
        if simulated is not None:
            for (k, prepared, ref, _), states in zip(pending, simulated):
                try:
                    agent = metrics_of_states(prepared, states[None])
                    results[k] = _scene_score(jobs[k].scene.token, ref, agent)
                except Exception as exc:  # noqa: BLE001
                    results[k] = SceneScore.invalid(jobs[k].scene.token, f"{type(exc).__name__}: {exc}")
    return [r for r in results if r is not None]


_WORKER_MEMO: dict = {}


def _worker(args: tuple) -> list[SceneScore]:
    jobs, cache_dir, planner = args
    return score_chunk(jobs, cache_dir, planner, memo=_WORKER_MEMO)


class PDMScorer:
    """NAVSIM v1.1 PDMS. ``workers``: processes (1 = in process); ``cache_dir``: on-disk reference cache
    for this dataset; ``chunk_size``: scenes simulated per batch; ``progress``: show a tqdm bar."""

    name = "pdms"

    def __init__(self, workers: int = 1, cache_dir: str | os.PathLike | None = None, chunk_size: int = 32,
                 progress: bool = False, planner: ReferencePlannerConfig | None = None, keep_states: bool = False):
        if int(workers) < 1 or int(chunk_size) < 1:
            raise ScoringError(f"workers and chunk_size must be >= 1, got {workers}, {chunk_size}")
        self.workers = int(workers)
        self.cache_dir = str(cache_dir) if cache_dir is not None else None
        self.chunk_size = int(chunk_size)
        self.progress = progress
        self.planner = planner or ReferencePlannerConfig()
        self.keep_states = keep_states
        self._memo: dict = {}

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
        chunks = [jobs[i:i + self.chunk_size] for i in range(0, len(jobs), self.chunk_size)]
        out: list[SceneScore] = []
        bar = _progress(len(jobs), self.progress)
        if self.workers == 1 or len(chunks) == 1:
            for chunk in chunks:
                out.extend(score_chunk(chunk, self.cache_dir, self.planner, memo=self._memo))
                bar.update(len(chunk))
        else:
            ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else None)
            with ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx) as pool:
                for res in pool.map(_worker, [(c, self.cache_dir, self.planner) for c in chunks]):
                    out.extend(res)
                    bar.update(len(res))
        bar.close()
        if not self.keep_states:
            for s in out:
                s.details.pop("simulated_states", None)
        return PDMSResult(out)

    def score_scene(self, scene: ScoringScene, prediction: Any) -> SceneScore:
        """One scene (in process)."""
        return score_chunk([_Job(scene, prediction)], self.cache_dir, self.planner, memo=self._memo)[0]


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
