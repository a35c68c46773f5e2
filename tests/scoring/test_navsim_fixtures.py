"""Every metric of every NAVSIM v1.1 reference scene, and every comfort fixture, reproduced."""

from __future__ import annotations

import numpy as np

from geovla_core.scoring.engine import PreparedScene, aggregate, evaluate_proposals
from geovla_core.scoring.metrics.comfort import TERMS, comfort_signals, comfort_terms
from geovla_core.scoring.pdms import PDMScorer
from geovla_core.scoring.scene import scene_from_dict
from geovla_core.scoring.trajectory import (
    agent_proposal_states,
    reference_proposal_states,
)

KEYS = {"nc": "no_at_fault_collisions", "dac": "drivable_area_compliance", "ep": "ego_progress",
        "ttc": "time_to_collision_within_bound", "comfort": "comfort", "ddc": "driving_direction_compliance",
        "score": "score"}


def _idx(values) -> list:
    return [None if not np.isfinite(v) else float(v) for v in values]


def test_fixture_scenes_match_navsim_on_every_metric_and_detail(navsim_scenes):
    assert len(navsim_scenes) == 60
    for rec in navsim_scenes:
        scene = scene_from_dict(rec["scene"])
        nav, det = rec["navsim"], rec["navsim"]["details"]
        prepared = PreparedScene.build(scene)
        inputs = np.stack([reference_proposal_states(scene.ego, scene.reference_trajectory),
                           agent_proposal_states(scene.ego, scene.agent_trajectory, 0.5)])
        # interpolation to 41 states and re-simulation
        np.testing.assert_allclose(inputs[:, :, :3], np.array(det["interpolated_input_states"])[:, :, :3],
                                   atol=1e-9, rtol=0, err_msg=scene.token)
        m = evaluate_proposals(prepared, inputs)
        np.testing.assert_allclose(m.states[1], nav["simulated_states"], atol=1e-8, rtol=0, err_msg=scene.token)
        np.testing.assert_allclose(m.states[0], det["reference_simulated_states"], atol=1e-8, rtol=0,
                                   err_msg=scene.token)
        agg = aggregate(m)
        ours = {"nc": m.nc, "dac": m.dac, "ep": agg.ep, "ttc": m.ttc, "comfort": m.comfort, "ddc": m.ddc,
                "score": agg.score}
        for ours_key, nav_key in KEYS.items():
            assert abs(ours[ours_key][1] - nav[nav_key]) < 1e-12, (scene.token, ours_key)
            assert abs(ours[ours_key][0] - det["reference"][nav_key]) < 1e-12, (scene.token, "ref", ours_key)
        np.testing.assert_allclose(m.progress_raw, det["progress_raw"], atol=1e-9, rtol=0, err_msg=scene.token)
        assert _idx(m.collision_step) == det["collision_time_idx"], scene.token
        assert _idx(m.ttc_step) == det["ttc_time_idx"], scene.token
        assert m.comfort_terms.tolist() == det["comfort_terms"], scene.token
        for j, name in enumerate(("multiple_lanes", "non_drivable_area", "oncoming_traffic")):
            assert m.ego_areas[:, :, j].tolist() == det["ego_areas"][name], (scene.token, name)
        first = []
        for contacts in m.contacts:
            seen: dict[str, int] = {}
            for c in contacts:
                seen.setdefault(c["token"], c["step"])
            first.append([{"time_idx": s, "token": t} for t, s in seen.items()])
        assert first == det["first_contacts"], scene.token


def test_fixture_scenes_through_the_batch_scorer(navsim_scenes):
    scenes = [scene_from_dict(r["scene"]) for r in navsim_scenes]
    preds = {s.token: {"poses": s.agent_trajectory.tolist(), "interval_length": 0.5} for s in scenes}
    result = PDMScorer(chunk_size=16).score(scenes, preds)
    assert result.summary()["n_invalid"] == 0
    for rec, s in zip(navsim_scenes, result.scenes):
        assert s.token == rec["scene"]["id"]
        for ours_key, nav_key in KEYS.items():
            assert abs(getattr(s, ours_key) - rec["navsim"][nav_key]) < 1e-12, (s.token, ours_key)
    expected = np.mean([r["navsim"]["score"] for r in navsim_scenes])
    assert abs(result.pdms - expected) < 1e-12


def test_the_fixtures_cover_every_metric_value(navsim_scenes):
    nc = [r["navsim"]["no_at_fault_collisions"] for r in navsim_scenes]
    assert {0.0, 0.5, 1.0} <= set(nc)
    assert sum(r["diag"]["fragile"] for r in navsim_scenes) >= 1  # NaN relative angles (quirk 1) included


def test_comfort_fixtures_signals_and_booleans(navsim_comfort):
    assert len(navsim_comfort) == 100
    states = np.array([r["states"] for r in navsim_comfort])
    time_s = np.array(navsim_comfort[0]["time_s"])
    for exact in (True, False):
        signals = comfort_signals(states, time_s, exact=exact)
        for name in TERMS:
            expected = np.array([r["signals"][name] for r in navsim_comfort])
            np.testing.assert_allclose(signals[name], expected, atol=1e-8 if exact else 2e-8, rtol=0, err_msg=name)
    terms = comfort_terms(states, time_s)
    expected = np.array([[r["navsim"][name] for name in TERMS] for r in navsim_comfort])
    assert (terms == expected).all()
    assert (terms.all(axis=1) == np.array([r["navsim"]["comfortable"] for r in navsim_comfort])).all()
    assert not expected.all(axis=0).any()  # each bound fails somewhere in the fixtures
