"""Hand-built scenes for every branch of every metric; expected values follow from NAVSIM's definitions."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from scipy.signal import savgol_filter

from geovla_core.scoring.drivable import MULTIPLE_LANES, NON_DRIVABLE_AREA, DrivableMap
from geovla_core.scoring.metrics.comfort import BOUNDS, TERMS, comfort_terms
from geovla_core.scoring.pdms import PDMScorer
from geovla_core.scoring.scene import MapPolygon, Track

from .conftest import constant_velocity, rect, road_scene, track

REAR_AXLE_TO_CENTER = 1.461


def score(scene, poses, interval=0.5):
    return PDMScorer(keep_states=True).score_scene(scene, {"poses": poses.tolist(), "interval_length": interval})


def contact_types(result) -> set[str]:
    return {c["type"] for c in result.details["contacts"]}


def first_type(result) -> str:
    return result.details["contacts"][0]["type"]


# ---- NC ------------------------------------------------------------------------------------------
def test_nc_stopped_ego_is_not_at_fault():
    # the ego stands still; a car drives into it from behind -> "stopped ego", ignored
    scene = road_scene(speed=0.0, reference_speed=0.0, tracks=(track("car", "vehicle", -12.0, 0.0, 6.0),))
    r = score(scene, np.zeros((8, 3)))
    assert contact_types(r) == {"stopped_ego"}
    assert r.nc == 1.0


def test_nc_rear_hit_is_not_at_fault():
    scene = road_scene(speed=3.0, tracks=(track("fast", "vehicle", -15.0, 0.0, 12.0),))
    r = score(scene, constant_velocity(3.0))
    assert "rear" in contact_types(r) and r.nc == 1.0


def test_nc_front_hit_is_at_fault_and_zero_for_agents():
    scene = road_scene(speed=10.0, tracks=(track("slow", "vehicle", 20.0, 0.0, 2.0),))
    r = score(scene, constant_velocity(10.0))
    # the first contact is with the front edge; an at-fault hit keeps counting (later steps: lateral)
    assert first_type(r) == "front" and r.details["contacts"][0]["at_fault"]
    assert r.nc == 0.0 and r.score == 0.0 and r.ep == 0.0


def _side_swipe(ego_y: float) -> object:
    # a car level with the ego, one lane to the left, drifting right into the ego's side
    scene = road_scene(speed=10.0, tracks=(track("side", "vehicle", 1.0, ego_y + 3.5, 10.0, -1.0, heading=0.0),))
    if ego_y:
        e = scene.ego
        scene = type(scene)(**{**scene.__dict__, "ego": type(e)(**{**e.__dict__, "y": ego_y})})
    return score(scene, constant_velocity(10.0))


def test_nc_lateral_hit_in_one_lane_is_not_at_fault():
    r = _side_swipe(0.0)
    assert contact_types(r) == {"lateral"} and r.nc == 1.0


def test_nc_lateral_hit_across_two_lanes_is_at_fault():
    r = _side_swipe(1.0)  # the ego box (y in [-0.15, 2.15]) straddles the lane boundary at y = 1.75
    assert contact_types(r) == {"lateral"} and r.nc == 0.0


def test_nc_static_object_scores_half():
    scene = road_scene(speed=10.0, tracks=(track("cone", "traffic_cone", 30.0, 0.0, 0.0, length=0.5, width=0.5),))
    r = score(scene, constant_velocity(10.0))
    assert first_type(r) == "stopped_track" and r.nc == 0.5
    assert r.score == pytest.approx(0.5 * (5 * r.ep + 5 * r.ttc + 2 * r.comfort) / 12)


def test_nc_stopped_vehicle_scores_zero():
    scene = road_scene(speed=10.0, tracks=(track("parked", "vehicle", 30.0, 0.0, 0.0),))
    r = score(scene, constant_velocity(10.0))
    assert first_type(r) == "stopped_track" and r.nc == 0.0


def test_nc_uses_the_first_appearance_speed():
    # quirk 2: a car standing at t = 0 that later rear-ends a slow ego counts as a stopped track (at fault)
    t = np.arange(51) * 0.1
    x = np.where(t < 1.0, -14.0, -14.0 + 15.0 * (t - 1.0))
    v = np.where(t < 1.0, 0.0, 15.0)
    states = np.column_stack([x, np.zeros(51), np.zeros(51), v, np.zeros(51)])
    scene = road_scene(speed=2.0, tracks=(Track("late", "vehicle", 4.5, 2.0, 1.5, states),))
    r = score(scene, constant_velocity(2.0))
    assert first_type(r) == "stopped_track" and r.nc == 0.0


# ---- DAC -----------------------------------------------------------------------------------------
def _areas(polygons, corners):
    dm = DrivableMap.build(polygons, (0.0, 0.0), ("lane_0",))
    coords = np.vstack([corners, np.mean(corners, axis=0)])[None, None]
    return dm.ego_areas(coords)[0][0, 0]


def _box(y_right: float) -> np.ndarray:
    # FL, RL, RR, FR of a 4 x 2 box whose right side is at y_right
    return np.array([[2.0, y_right + 2], [-2.0, y_right + 2], [-2.0, y_right], [2.0, y_right]])


def test_dac_one_corner_off_road():
    road = (MapPolygon("rb", "ROADBLOCK", rect(-10, -1.0, 10, 5.0)),)
    corners = _box(-0.5)
    assert not _areas(road, corners)[NON_DRIVABLE_AREA]
    corners[3, 1] = -1.01  # only the front-right corner leaves the roadblock
    assert _areas(road, corners)[NON_DRIVABLE_AREA]


def test_dac_corner_on_the_boundary_is_outside_and_corners_may_use_different_polygons():
    road = (MapPolygon("a", "ROADBLOCK", rect(-10, -1.0, 0.0, 5.0)), MapPolygon("b", "ROADBLOCK", rect(0.0, -1.0, 10, 5.0)))
    assert not _areas(road, _box(0.0))[NON_DRIVABLE_AREA]  # rear corners in a, front corners in b
    assert _areas(road, _box(-1.0))[NON_DRIVABLE_AREA]  # right corners exactly on the boundary
    lanes_only = (MapPolygon("lane_0", "LANE", rect(-10, -1.0, 10, 5.0)),)  # quirk 4: lanes do not count
    assert _areas(lanes_only, _box(0.0))[NON_DRIVABLE_AREA]


def test_multiple_lanes_flag():
    lanes = (MapPolygon("lane_0", "LANE", rect(-10, -2, 10, 1.0)), MapPolygon("lane_1", "LANE", rect(-10, 1.0, 10, 4)))
    assert not _areas(lanes, _box(-1.5))[MULTIPLE_LANES]  # y in [-1.5, 0.5]: one lane holds all corners
    assert _areas(lanes, _box(0.0))[MULTIPLE_LANES]  # y in [0, 2]: corners in both lanes


def test_dac_scene_drifting_off_road():
    scene = road_scene(speed=8.0)
    r = score(scene, constant_velocity(8.0, lateral=-3.0))  # right edge of the road is y = -1.75
    assert r.dac == 0.0 and r.score == 0.0 and r.ep == 0.0
    assert score(scene, constant_velocity(8.0)).dac == 1.0


# ---- TTC -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("gap, expected", [(22.0, 0.0), (26.0, 1.0)])
def test_ttc_vehicle_ahead_within_the_projection(gap, expected):
    # ego 10 m/s behind a 5 m/s lead: the gap closes 5 m/s (2 m left at 4 s for gap 22: no collision);
    # the projection at step t + 9 adds 10 * 0.9 - 5 * 0.9 = 4.5 m of closing, so the projected box
    # reaches the lead once gap - 5 t < 4.5 (t > 3.5 s for gap 22; never within 4 s for gap 26)
    front = 4.049  # rear axle to front bumper
    lead = track("lead", "vehicle", front + gap + 2.25, 0.0, 5.0)
    r = score(road_scene(speed=10.0, tracks=(lead,)), constant_velocity(10.0))
    assert r.nc == 1.0 and r.ttc == expected


def test_ttc_skips_a_stopped_ego():
    cone = track("cone", "traffic_cone", 4.049 + 0.3 + 0.25, 0.0, 0.0, length=0.5, width=0.5)
    r = score(road_scene(speed=0.0, reference_speed=0.0, tracks=(cone,)), np.zeros((8, 3)))
    assert r.ttc == 1.0 and r.nc == 1.0


# ---- comfort -------------------------------------------------------------------------------------
T = np.arange(41) * 0.1


def _states(ax=None, ay=None, heading=None) -> np.ndarray:
    s = np.zeros((1, 41, 11))
    s[0, :, 0] = 10 * T
    for col, v in ((5, ax), (6, ay), (2, heading)):
        if v is not None:
            s[0, :, col] = v
    return s


def _jerk_of_unit_ramp() -> float:
    """Peak |jerk| of a = t by the definition: savgol(8, 2) smoothing (rounded), then a window-41 order-2
    derivative. The EVEN window 8 evaluates between samples inside and on the samples at the edges, so a
    ramp of slope 1 does not give jerk 1 exactly; bounds are tested against this peak."""
    smooth = np.round(savgol_filter(T, window_length=8, polyorder=2), 8)
    return float(np.abs(savgol_filter(smooth, window_length=41, polyorder=2, deriv=1, delta=0.1)).max())


_JERK_GAIN = _jerk_of_unit_ramp()


def _term(states, name) -> bool:
    return bool(comfort_terms(states)[0, TERMS.index(name)])


@pytest.mark.parametrize("name, make, bound", [
    ("lon_acceleration", lambda v: _states(ax=np.full(41, v)), BOUNDS["lon_acceleration"][1]),
    ("lon_acceleration", lambda v: _states(ax=np.full(41, -v)), -BOUNDS["lon_acceleration"][0]),
    ("lat_acceleration", lambda v: _states(ay=np.full(41, v)), BOUNDS["lat_acceleration"][1]),
    ("jerk_magnitude", lambda v: _states(ax=v * T / _JERK_GAIN), BOUNDS["jerk_magnitude"][1]),
    ("lon_jerk", lambda v: _states(ax=-v * T / _JERK_GAIN), BOUNDS["lon_jerk"][1]),
    ("yaw_rate", lambda v: _states(heading=v * T), BOUNDS["yaw_rate"][1]),
    ("yaw_acceleration", lambda v: _states(heading=0.5 * v * T**2), BOUNDS["yaw_acceleration"][1]),
])
def test_comfort_bound_just_inside_and_just_outside(name, make, bound):
    assert _term(make(bound - 0.01), name)
    assert not _term(make(bound + 0.01), name)


def test_comfort_yaw_terms_use_window_five_whatever_they_are_given():
    # a heading wiggle: a 5-sample fit follows it (yaw rate > 0.95), a 41-sample fit would smooth it away
    heading = 0.1 * np.sin(2 * np.pi * T / 0.8)
    w5 = savgol_filter(heading, window_length=5, polyorder=2, deriv=1, delta=0.1)
    w41 = savgol_filter(heading, window_length=41, polyorder=2, deriv=1, delta=0.1)
    assert np.abs(w5).max() > 0.95 > np.abs(w41).max()
    assert not _term(_states(heading=heading), "yaw_rate")


# ---- EP ------------------------------------------------------------------------------------------
def _centre_progress(result) -> float:
    s = result.details["simulated_states"]
    cx = s[:, 0] + REAR_AXLE_TO_CENTER * np.cos(s[:, 2])  # centreline is the x axis
    return float(cx[-1] - cx[0])


def test_ep_is_progress_over_the_best_proposal_above_5_m():
    scene = road_scene(speed=5.0, reference_speed=10.0)
    r = score(scene, constant_velocity(5.0))
    ref = r.details["reference_progress_raw"]
    assert ref > 5.0 and r.details["progress_raw"] == pytest.approx(_centre_progress(r), abs=1e-9)
    assert r.ep == pytest.approx(_centre_progress(r) / max(ref, _centre_progress(r)), abs=1e-12)
    assert 0.3 < r.ep < 0.7


def test_ep_is_one_when_every_proposal_stays_below_5_m():
    r = score(road_scene(speed=1.0, reference_speed=0.75), constant_velocity(1.0))
    assert max(r.details["progress_raw"], r.details["reference_progress_raw"]) <= 5.0
    assert r.ep == 1.0
    # the road ends at x = 9.5: the reference's front reaches ~7 m, the agent's ~10 m (off the road)
    short = (MapPolygon("rb", "ROADBLOCK", rect(-50, -1.75, 9.5, 5.25)), MapPolygon("lane_0", "LANE", rect(-50, -1.75, 9.5, 1.75)))
    off = score(road_scene(speed=1.5, reference_speed=0.75, polygons=short), constant_velocity(1.5))
    assert off.details["reference"]["dac"] == 1.0 and off.details["reference"]["ep"] == 1.0
    assert off.dac == 0.0 and off.ep == 0.0


def test_ep_agent_better_than_reference_gets_one():
    r = score(road_scene(speed=10.0, reference_speed=4.0), constant_velocity(10.0))
    assert r.ep == 1.0 and r.score == 1.0


def test_progress_is_clipped_at_zero_when_reversing():
    r = score(road_scene(speed=0.0, reference_speed=5.0), constant_velocity(-1.0))
    assert r.details["progress_raw"] == 0.0 and r.ep == 0.0


def test_shapely_contains_semantics_used_for_dac():
    # the exact predicate NAVSIM relies on: a point on the boundary is not contained
    poly = shapely.Polygon(rect(0, 0, 1, 1))
    assert not shapely.contains_xy(poly, 1.0, 0.5) and shapely.contains_xy(poly, 0.999, 0.5)
