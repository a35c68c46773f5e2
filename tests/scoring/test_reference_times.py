"""A scoring scene's reference trajectory with its own times (``reference_time_us``): validated with one-line errors,
kept by the JSON form, the worker packing and the cache fingerprint, and sampled at NAVSIM's query times; a scene
without times is what it was (the reference at t0 + k * 0.1 s)."""

from __future__ import annotations

import dataclasses
import json
import pickle

import numpy as np
import pytest

from geovla_core.scoring import PDMScorer, SceneFormatError, scene_from_dict
from geovla_core.scoring.cache import scene_fingerprint
from geovla_core.scoring.trajectory import reference_proposal_states, sample_times_us

from .conftest import road_scene, track

AGENT = {"poses": [[5.0 * (k + 1), 0.0, 0.0] for k in range(8)], "interval_length": 0.5}


def _record(times) -> dict:
    rec = road_scene().to_dict()
    rec["reference_time_us"] = times
    return rec


GRID = [1_000_000 + k * 100_000 for k in range(41)]


@pytest.mark.parametrize("times, message", [
    ("1,2,3", r"reference_time_us: expected a list of 41 integer times \(one per reference_trajectory state\), "
              r"got str"),
    (GRID[:-1], r"reference_time_us: expected a list of 41 integer times .*, got 40"),
    (GRID[:5] + [1.5e6] + GRID[6:], r"reference_time_us\[5\]: expected an integer time in microseconds, got 1500000.0"),
    ([True] + GRID[1:], r"reference_time_us\[0\]: expected an integer time in microseconds, got True"),
    (GRID[:-1] + [2**63], r"reference_time_us\[40\]: expected an integer time in microseconds"),
    (GRID[:3] + [GRID[2]] + GRID[4:], r"reference_time_us\[3\]: times must increase, got 1200000 after 1200000"),
])
def test_bad_reference_times_are_one_line_errors_naming_the_field(times, message):
    with pytest.raises(SceneFormatError, match=r"^scenes.jsonl:2 \(hand\)\." + message) as err:
        scene_from_dict(_record(times), where="scenes.jsonl:2")
    assert "\n" not in str(err.value)


def test_times_without_a_reference_are_refused():
    rec = _record(GRID)
    del rec["reference_trajectory"]
    with pytest.raises(SceneFormatError, match=r"\(hand\)\.reference_time_us: given without a reference_trajectory"):
        scene_from_dict(rec)


def test_a_reference_with_its_own_times_may_be_shorter_than_4_s():
    rec = _record(GRID[:21])
    rec["reference_trajectory"] = rec["reference_trajectory"][:21]
    assert len(scene_from_dict(rec).reference_trajectory) == 21
    del rec["reference_time_us"]  # without times the 41 states at t0 + k * 0.1 s are required
    with pytest.raises(SceneFormatError, match=r"reference_trajectory: expected at least 41 rows, got 21"):
        scene_from_dict(rec)


def test_times_on_the_grid_score_as_no_times_and_only_set_times_enter_the_fingerprint():
    plain = road_scene()
    timed = dataclasses.replace(plain, reference_time_us=np.array(GRID, dtype=np.int64))
    np.testing.assert_array_equal(
        reference_proposal_states(timed.ego, timed.reference_trajectory, timed.reference_time_us),
        reference_proposal_states(plain.ego, plain.reference_trajectory))
    a, b = (PDMScorer().score([s], {s.token: AGENT}).scenes[0] for s in (plain, timed))
    assert a.row() == b.row()
    assert scene_fingerprint(timed) != scene_fingerprint(plain)  # a cached reference of one is never the other's
    assert "reference_time_us" not in plain.to_dict()
    assert scene_fingerprint(dataclasses.replace(timed, reference_time_us=None)) == scene_fingerprint(plain)


def test_reference_times_are_used():
    plain = road_scene(speed=10.0)
    slow = dataclasses.replace(plain, reference_time_us=np.array([1_000_000 + k * 200_000 for k in range(41)]))
    states = reference_proposal_states(slow.ego, slow.reference_trajectory, slow.reference_time_us)
    # the same path in twice the time, at NAVSIM's query times (some truncated 1 us before the grid)
    np.testing.assert_allclose(states[:, 0], 5.0 * (sample_times_us(slow.ego.time_us) - slow.ego.time_us) * 1e-6,
                               rtol=0, atol=1e-9)


def test_times_that_do_not_fit_the_states_cost_only_their_scene():
    good = road_scene(token="good")
    bad = dataclasses.replace(road_scene(token="bad"), reference_time_us=np.arange(5))
    with pytest.raises(SceneFormatError, match="expected 41 increasing times"):
        reference_proposal_states(bad.ego, bad.reference_trajectory, bad.reference_time_us)
    result = PDMScorer().score([good, bad], {"good": AGENT, "bad": AGENT})
    assert [s.valid for s in result.scenes] == [True, False]


def test_json_and_worker_packing_keep_reference_times_and_per_frame_box_sizes():
    grown = track("lead", "vehicle", 30.0, 0.0, 5.0)
    sizes = np.column_stack([np.linspace(4.5, 5.0, 51), np.full(51, 2.0)])
    scene = dataclasses.replace(road_scene(tracks=(grown, track("other", "vehicle", 60.0, 3.5, 5.0))),
                                reference_time_us=np.array([1_000_000 + k * 70_000 for k in range(41)]))
    scene = dataclasses.replace(scene, tracks=(dataclasses.replace(grown, sizes=sizes), scene.tracks[1]))
    for back in (scene_from_dict(json.loads(json.dumps(scene.to_dict()))),
                 pickle.loads(pickle.dumps(scene))):  # noqa: S301 - our own object, as sent to worker processes
        assert scene_fingerprint(back) == scene_fingerprint(scene)
        assert back.to_dict() == scene.to_dict()
        np.testing.assert_array_equal(back.reference_time_us, scene.reference_time_us)
        np.testing.assert_array_equal(back.tracks[0].sizes, sizes)
        assert back.tracks[1].sizes is None
