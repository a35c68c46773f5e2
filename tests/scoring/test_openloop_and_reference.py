"""Open-loop L2 / collision rate, and the PDM-Closed-like reference planner."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from geovla_core.scoring import OpenLoopScorer, PDMScorer
from geovla_core.scoring.engine import PreparedScene
from geovla_core.scoring.reference_planner import unroll_proposals

from .conftest import constant_velocity, road_scene, track


def test_open_loop_l2_and_collision():
    scene = dataclasses.replace(road_scene(tracks=(track("parked", "vehicle", 35.0, 0.0, 0.0),)),
                                expert_trajectory=constant_velocity(5.0), expert_interval_s=0.5)
    shifted = constant_velocity(5.0) + np.array([0.0, 1.0, 0.0])  # 1 m to the left at every pose
    res = OpenLoopScorer().score([scene], {scene.token: shifted})
    s = res.scenes[0]
    # interpolation from the origin: at 1, 2, 3 s the prediction is 1 m to the left of the expert
    assert s.l2 == pytest.approx({1.0: 1.0, 2.0: 1.0, 3.0: 1.0})
    assert not s.collision
    fast = OpenLoopScorer().score([scene], {scene.token: constant_velocity(10.0)}).scenes[0]
    assert fast.collision  # its front (x + 4.05) passes the parked car's rear (x = 32.75) within 4 s
    assert fast.l2[2.0] == pytest.approx(10.0)
    summary = OpenLoopScorer().score([scene, dataclasses.replace(scene, token="b")],
                                     {scene.token: shifted, "b": constant_velocity(10.0)}).summary()
    assert summary["collision_rate"] == 0.5 and summary["l2_1s"] == pytest.approx(3.0)


def test_open_loop_needs_the_expert():
    scene = road_scene()
    res = OpenLoopScorer().score([scene], {scene.token: constant_velocity(5.0)})
    assert res.summary()["n_invalid"] == 1


def test_reference_planner_unrolls_15_idm_proposals():
    prepared = PreparedScene.build(dataclasses.replace(road_scene(speed=8.0), reference_trajectory=None))
    props = unroll_proposals(prepared)
    assert props.shape == (15, 41, 11)
    progress = props[:, -1, 0] - props[:, 0, 0]
    assert np.all(np.diff(progress[:5]) > 0)  # higher speed fractions drive further
    assert props[5:10, 10, 1] == pytest.approx(-1.0, abs=1e-6) and props[10:, 10, 1] == pytest.approx(1.0, abs=1e-6)


def test_reference_planner_stops_behind_a_parked_car_and_normalises_ep():
    scene = dataclasses.replace(road_scene(speed=8.0, tracks=(track("parked", "vehicle", 45.0, 0.0, 0.0),)),
                                reference_trajectory=None)
    r = PDMScorer().score_scene(scene, constant_velocity(4.0))
    assert r.details["reference"]["nc"] == 1.0 and r.details["reference"]["dac"] == 1.0
    assert r.details["reference_progress_raw"] > 5.0
    assert r.ep == pytest.approx(min(1.0, r.details["progress_raw"] / r.details["reference_progress_raw"]))
    free = dataclasses.replace(road_scene(speed=8.0), reference_trajectory=None)
    rf = PDMScorer().score_scene(free, constant_velocity(4.0))
    assert rf.details["reference_progress_raw"] > r.details["reference_progress_raw"]


def test_pdm_closed_forecast_is_navsims():
    """PDMObservation.update: t0 objects within 100 m of the ego centre, nearest 50 vehicles, constant
    velocity along the heading (reversed for a car driving backwards), a map every 2nd step; objects
    overlapping the ego at t0 are dropped."""
    from geovla_core.scoring.constants import ReferencePlannerConfig
    from geovla_core.scoring.reference_planner import forecast_tracks
    from geovla_core.scoring.trajectory import initial_state_array

    cars = tuple(track(f"car{i}", "vehicle", 10.0 + i, 20.0, 5.0) for i in range(60))
    others = (track("far", "vehicle", 102.0, 0.0, 1.0), track("overlap", "vehicle", 2.0, 0.0, 1.0),
              track("back", "vehicle", 30.0, -5.0, -2.0, heading=0.0), track("cone", "traffic_cone", 20.0, -3.0, 0.0),
              track("later", "vehicle", 40.0, 5.0, 1.0, frames=range(10, 51)))
    scene = road_scene(tracks=cars + others)
    out = {t.token: t for t in forecast_tracks(scene.tracks, initial_state_array(scene.ego), ReferencePlannerConfig())}
    assert "far" not in out and "overlap" not in out and "later" not in out and "cone" in out
    # the 50 nearest vehicles (the overlapping one and "back" among them), then the overlapping one dropped
    assert sum(k.startswith("car") for k in out) == 48 and "car47" in out and "car48" not in out
    back = out["back"].states
    assert back[2, 0] == pytest.approx(30.0 - 2.0 * 0.2) and np.all(back[:, 2] == 0.0)  # heading kept, moves -x
    assert np.array_equal(back[3], back[2]) and not np.array_equal(back[4], back[3])  # every 2nd step
    assert list(out)[0] == "cone"  # static objects first, as in NAVSIM's occupancy maps


def test_pdm_closed_trajectory_has_51_states_and_starts_braking():
    from geovla_core.scoring.constants import ReferencePlannerConfig
    from geovla_core.scoring.reference_planner import ProposalGenerator, plan_reference, planning_inputs

    prepared = PreparedScene.build(dataclasses.replace(road_scene(speed=8.0), reference_trajectory=None))
    traj = plan_reference(prepared)
    assert traj.shape == (51, 3) and np.all(np.diff(traj[:, 0]) > 0)
    gen = ProposalGenerator([planning_inputs(prepared)], ReferencePlannerConfig())
    # step 1 sees the all-zero initial lead (searched every 2nd step only): every proposal brakes
    assert np.all(gen.idm[:, 1, 1] == pytest.approx(8.0 - 0.3))
    assert gen.idm[4, 2, 1] > gen.idm[4, 1, 1]  # then the free-road lead: the full-speed proposal accelerates
