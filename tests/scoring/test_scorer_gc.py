"""``PDMScorer.score`` leaves the objects that exist when it starts out of the garbage collections it
triggers (``gc.freeze`` for the call), and leaves the collector as it found it: nothing stays frozen after
the call, and a freeze made by someone else (a forked worker's) is not undone."""

from __future__ import annotations

import gc

import pytest

from geovla_core.scoring import PDMScorer, pdms


@pytest.fixture()
def few(repeated_navsim):
    scenes, preds = repeated_navsim(3)
    return scenes[:6], {s.token: preds[s.token] for s in scenes[:6]}


def _frozen_while_scoring(monkeypatch) -> list[int]:
    seen = []
    real = pdms.score_chunk

    def spy(*args, **kwargs):
        seen.append(gc.get_freeze_count())
        return real(*args, **kwargs)

    monkeypatch.setattr(pdms, "score_chunk", spy)
    return seen


def test_objects_from_before_the_call_are_frozen_during_it_and_thawed_after(few, monkeypatch):
    scenes, preds = few
    gc.unfreeze()  # as in a process where nothing froze objects before
    seen = _frozen_while_scoring(monkeypatch)
    result = PDMScorer().score(scenes, preds)
    assert result.summary()["n_valid"] == len(scenes)
    assert seen and min(seen) > 0
    assert gc.get_freeze_count() == 0


def test_a_freeze_made_before_the_call_is_left_alone(few, monkeypatch):
    scenes, preds = few
    gc.freeze()
    try:
        PDMScorer().score(scenes, preds)
        assert gc.get_freeze_count() > 0  # gc.unfreeze() would have emptied the permanent generation
    finally:
        gc.unfreeze()


class _Boom(PDMScorer):
    def _score_jobs(self, jobs, bar):
        assert gc.get_freeze_count() > 0
        raise RuntimeError("boom inside the call")


def test_a_call_that_raises_thaws_too(few):
    scenes, preds = few
    gc.unfreeze()
    with pytest.raises(RuntimeError, match="boom inside the call"):
        _Boom().score(scenes, preds)
    assert gc.get_freeze_count() == 0
