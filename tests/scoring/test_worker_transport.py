"""Scenes reach the scorer's worker processes without pickling when the workers fork during the call.

A fresh ``PDMScorer(workers=2)`` forks its worker at the first submit of ``score()`` (this process scores
the other share); it inherits the call's jobs and gets (start, stop) slices. A second call on the same
scorer ships pickled chunks. Both must give exactly the in-process scores, and a bad prediction must still
cost exactly its own scene.
"""

from __future__ import annotations

import dataclasses
import os
import signal

import pytest

from geovla_core.executors import ExecutorError, LocalExecutor
from geovla_core.scoring import PDMScorer, pdms

METRICS = ("nc", "dac", "ddc", "ttc", "comfort", "ep", "score")


@pytest.fixture(scope="module")
def scenes_preds(repeated_navsim):
    scenes, preds = repeated_navsim(25)
    return scenes, preds


def _same(a, b):
    assert [s.token for s in a.scenes] == [s.token for s in b.scenes]
    for x, y in zip(a.scenes, b.scenes):
        assert x.valid == y.valid and x.reason == y.reason
        if x.valid:
            assert all(getattr(x, k) == getattr(y, k) for k in METRICS), x.token


def test_fresh_workers_inherit_the_scenes_and_score_as_in_process(scenes_preds, monkeypatch):
    scenes, preds = scenes_preds
    bad = dict(preds)
    for k in (4, 7):  # chunk 1 (the worker's) and chunk 2 (this process's share)
        bad[scenes[k].token] = {"poses": [[1e300, 1e300, 0.0]] * 8, "interval_length": 0.5}
    alone = PDMScorer(chunk_size=4).score(scenes, bad)
    shipped = []
    real_map = LocalExecutor.map
    monkeypatch.setattr(LocalExecutor, "map", lambda self, fn, tasks, **kw: shipped.extend(t[0] for t in tasks)
                        or real_map(self, fn, tasks, **kw))
    with PDMScorer(workers=2, chunk_size=4) as scorer:
        assert scorer.executor.forks_next_map(2)
        first = scorer.score(scenes, bad)
        assert all(isinstance(c, pdms._Inherited) for c in shipped)  # slices, not scenes
        assert len(shipped) % 2 == 0 and max(c.stop - c.start for c in shipped) <= 4
        assert not pdms._INHERITED  # the parent drops its reference after the call
        # workers=2: this process scores every other chunk itself beside one worker process
        assert not scorer.executor.forks_next_map(2) and len(scorer.executor.worker_pids()) == 1
        shipped.clear()
        copies = [dataclasses.replace(s) for s in scenes]  # other scene objects: pickled chunks
        second = scorer.score(copies, bad)
        assert shipped and all(isinstance(c, list) for c in shipped)
    _same(alone, first)
    _same(alone, second)
    assert pdms._balanced_chunks(25, 4, 2)[1:3] == [(3, 6), (6, 9)]
    assert [s.token for s in first.scenes if not s.valid] == [scenes[4].token, scenes[7].token]


def test_the_same_scenes_again_reach_running_workers_as_slices_with_only_the_new_predictions(scenes_preds,
                                                                                              monkeypatch):
    scenes, preds = scenes_preds
    moved = {t: {"poses": [[x + 0.5, y, h] for x, y, h in p["poses"]], "interval_length": p["interval_length"]}
             for t, p in preds.items()}
    moved[scenes[4].token] = {"poses": [[1e300, 1e300, 0.0]] * 8, "interval_length": 0.5}  # the worker's chunk 1
    tasks_seen = []
    real_map = LocalExecutor.map
    monkeypatch.setattr(LocalExecutor, "map", lambda self, fn, tasks, **kw: tasks_seen.append(tasks)
                        or real_map(self, fn, tasks, **kw))
    with PDMScorer(workers=2, chunk_size=4) as scorer:
        first = scorer.score(scenes, preds)
        again = scorer.score(scenes, moved)  # the very scene objects the worker inherited, new predictions
        copies = scorer.score([dataclasses.replace(s) for s in scenes], moved)
        last = scorer.score(scenes, moved)  # the worker dropped what it inherited when copies came
    fork, reuse, shipped, after = tasks_seen
    assert all(isinstance(t[0], pdms._Inherited) and t[1] is None for t in fork)
    assert [t[0] for t in reuse] == [t[0] for t in fork]  # the fork's slices again ...
    # ... with this call's predictions
    assert [t[1] for t in reuse] == [[moved[s.token] for s in scenes[c.start:c.stop]] for c, *_ in fork]
    assert all(isinstance(t[0], list) and t[1] is None for t in shipped + after)
    _same(PDMScorer(chunk_size=4).score(scenes, preds), first)
    alone = PDMScorer(chunk_size=4).score(scenes, moved)
    for r in (again, copies, last):
        _same(alone, r)
    assert [s.token for s in again.scenes if not s.valid] == [scenes[4].token]
    assert any(a.score != b.score for a, b in zip(first.scenes, again.scenes) if b.valid)  # new predictions scored


def _killed(args):
    os.kill(os.getpid(), signal.SIGKILL)


def test_a_killed_scoring_worker_is_one_executor_error(scenes_preds, monkeypatch):
    scenes, preds = scenes_preds
    monkeypatch.setattr(pdms, "_worker", _killed)  # inherited by the worker at the fork
    with PDMScorer(workers=2, chunk_size=4) as scorer:
        with pytest.raises(ExecutorError, match=r"^task \d+ of 8 did not (start|finish): local worker process \d+ "
                                                r"was killed by SIGKILL"):
            scorer.score(scenes, preds)


def test_balanced_chunks_cover_every_job_once():
    for n in (1, 2, 5, 63, 64, 65, 960, 1001):
        for size in (1, 7, 64):
            for workers in (1, 2, 3):
                b = pdms._balanced_chunks(n, size, workers)
                assert [i for lo, hi in b for i in range(lo, hi)] == list(range(n))
                assert max(hi - lo for lo, hi in b) <= size
                lengths = [hi - lo for lo, hi in b]
                assert max(lengths) - min(lengths) <= 1
                assert len(b) % workers == 0 or len(b) == n  # equal shares unless jobs are too few


def test_a_cold_batch_of_one_chunk_uses_the_workers_a_given_reference_one_does_not(scenes_preds):
    scenes, preds = scenes_preds
    cold = [dataclasses.replace(s, reference_trajectory=None) for s in scenes[:20]]
    given = [s for s in scenes[:20] if s.reference_trajectory is not None]
    sub = {s.token: preds[s.token] for s in cold}
    alone = PDMScorer().score(cold, sub)
    with PDMScorer(workers=2) as scorer:  # 20 cold scenes: under chunk_size=128, yet planned on both workers
        pooled = scorer.score(cold, sub)
        assert len(scorer.executor.worker_pids()) == 1  # beside this process
    _same(alone, pooled)
    assert given
    with PDMScorer(workers=2) as scorer:  # the given-reference path of the same size stays in process
        scorer.score(given, {s.token: preds[s.token] for s in given})
        assert scorer.executor.worker_pids() == []


def test_a_changed_planner_replans_in_this_process_share_as_in_the_workers(scenes_preds):
    scenes, preds = scenes_preds
    cold = [dataclasses.replace(s, reference_trajectory=None) for s in scenes[:8]]
    preds = {s.token: preds[s.token] for s in cold}
    other = dataclasses.replace(pdms.ReferencePlannerConfig(), speed_limit_fractions=(0.3,), lateral_offsets=())
    with PDMScorer(workers=2, chunk_size=2) as scorer:
        scorer.score(cold, preds)
        scorer.planner = other
        again = scorer.score(cold, preds)
    want = PDMScorer(planner=other).score(cold, preds)
    assert any(a.ep != b.ep or a.score != b.score
               for a, b in zip(PDMScorer().score(cold, preds).scenes, want.scenes))  # the planners differ here
    _same(again, want)
