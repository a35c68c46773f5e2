"""Planning scenes on real maps -> scoring scenes; the logged human driver scores NC = 1, DAC ~ 1."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from geovla_core.scoring import PDMScorer
from geovla_core.scoring.from_scene import human_predictions, navsim_type, scoring_scene

pytestmark = pytest.mark.slow  # loads a real CommonRoad map and plans 15 reference proposals per scene


@pytest.fixture(scope="module")
def us101():
    from geovla_core.maps import load_map, load_tracks
    from geovla_core.scenes.logged import logged_scenes
    from geovla_core.scenes.scene import MapRef, bundled_maps_dir

    path = bundled_maps_dir() / "commonroad" / "USA_US101-4_1_T-1.xml"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rmap = load_map(path)
        scenes = logged_scenes(rmap, MapRef.for_file(path, rmap.name), load_tracks(path), stride_s=4.0)
    return rmap, scenes


def test_conversion_keeps_layers_route_and_tracks(us101):
    rmap, scenes = us101
    s = scenes[0]
    sc = scoring_scene(s, rmap)
    layers = {p.layer for p in sc.polygons}
    assert {"LANE", "ROADBLOCK"} <= layers
    assert set(sc.route_lane_ids) == set(s.route.lane_ids)
    assert sc.ego.x == pytest.approx(s.ego_pose[0]) and sc.ego.vx == pytest.approx(s.ego_state.velocity[0])
    assert all(t.states.shape == (51, 5) for t in sc.tracks) and len(sc.tracks) >= 1
    assert np.allclose(sc.expert_trajectory, s.expert.poses)
    assert sc.to_dict()["format"] == "navsim-ref-scene/1"


def test_logged_humans_score_nc_one_and_dac_nearly_always(us101):
    rmap, scenes = us101
    converted = [scoring_scene(s, rmap) for s in scenes]
    result = PDMScorer().score(converted, human_predictions(converted))
    summary = result.summary()
    assert summary["n_invalid"] == 0 and summary["n_scenes"] >= 10
    assert summary["nc"] == 1.0  # NAVSIM's human agent: NC 100
    # DAC: a Pacifica box on the logged centre grazes the road edge in a few NGSIM scenes (by < 10 cm)
    assert summary["dac"] >= 0.85


def test_type_mapping():
    assert navsim_type("car") == navsim_type("Truck") == "vehicle"
    assert navsim_type("pedestrian") == "pedestrian" and navsim_type("bicycle") == "bicycle"
    assert navsim_type("constructionZone") == "czone_sign" and navsim_type("building") == "generic_object"
