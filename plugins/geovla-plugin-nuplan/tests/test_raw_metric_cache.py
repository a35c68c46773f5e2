"""NAVSIM metric caches rebuilt from raw OpenScene logs + nuPlan maps, against NAVSIM's own caches and scores.

The 21 scenes of ``data/navsim-raw`` (1) and ``data/navsim-raw-b`` (20: multi-lane road, curve, 4-way
junction; leads, stopped cars, cut-in, oncoming / crossing traffic, pedestrians, static objects, standstill)
come with the metric caches NAVSIM v1.1's ``run_metric_caching`` wrote from them (real PDM-Closed output) and
NAVSIM's ``run_pdm_score`` results for the constant-velocity and logged-expert agents (see data/PROVENANCE.md).
Three stages are checked on every scene:

a. the core's PDM-Closed on the cache's own inputs (ego, t0 objects, centreline, route lanes, drivable map,
   speed limit of the starting lane from the map) reproduces the cache's trajectory;
b. raw logs + map -> the cache's ego state, observation, drivable map, route lanes and centreline;
c. end to end from the raw files: both agents' scores equal NAVSIM's.
"""

from __future__ import annotations

import csv
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import shapely

from geovla_core.errors import DatasetError, MapError
from geovla_core.scoring import PDMScorer, ScoringScene
from geovla_core.scoring.ego_box import box_coords
from geovla_core.scoring.engine import PreparedScene
from geovla_core.scoring.reference_planner import plan_reference
from geovla_plugin_nuplan.map_api import MapAPI
from geovla_plugin_nuplan.nuplan_map import read_nuplan_layers
from geovla_plugin_nuplan.pdm_map import drivable_map, pdm_closed_map, starting_lane
from geovla_plugin_nuplan.raw_metric_cache import build_metric_cache, log_scenes

metric_cache = pytest.importorskip("geovla_adapter_navsim.metric_cache")  # NAVSIM's caches, read by the adapter

DATA = Path(__file__).parent / "data"
SETS = ("navsim-raw", "navsim-raw-b")
TOL_M = 1e-6
TOL_SCORE = 1e-6


@lru_cache(maxsize=None)
def map_api(name: str) -> MapAPI:
    return MapAPI(read_nuplan_layers(next((DATA / name / "maps" / "us-ma-boston").glob("*/map.gpkg"))))


@lru_cache(maxsize=None)
def scenes(name: str) -> dict:
    """token -> (raw rebuild, NAVSIM's cache) for every scene of a set."""
    out = {}
    for log in sorted((DATA / name / "navsim_logs" / "synthetic").glob("*.pkl")):
        for frames in log_scenes(log):
            raw = build_metric_cache(frames, map_api(name), where=str(log))
            cache_file = next((DATA / name / "metric_cache" / log.stem).glob(f"*/{raw.token}/metric_cache.pkl"))
            out[raw.token] = (raw, metric_cache.read_metric_cache(cache_file))
    return out


def all_scenes():
    return [(name, token) for name in SETS for token in sorted(scenes(name))]


def test_every_cached_scene_is_rebuilt():
    assert len(scenes("navsim-raw")) == 1 and len(scenes("navsim-raw-b")) == 20
    for name in SETS:
        listed = (DATA / name / "metric_cache" / "metadata" / "metric_cache_metadata_node_0.csv").read_text().split()[1:]
        assert sorted(Path(p).parts[-2] for p in listed) == sorted(scenes(name))


@pytest.mark.parametrize("name,token", all_scenes())
def test_a_pdm_closed_on_the_caches_inputs_reproduces_its_trajectory(name, token):
    _, mc = scenes(name)[token]
    cache_scene = mc.to_scoring_scene()
    # the speed limit is not in the cache: PDM-Closed reads it from the starting lane of the map
    api = map_api(name)
    lanes = {i: api.lanes.get(i) or api.connectors[i] for i in mc.route_lane_ids}
    drivable = (list(mc.drivable_tokens), list(mc.drivable_layers), list(mc.drivable_polygons))
    pose = np.array([mc.ego.x, mc.ego.y, mc.ego.heading])
    lane = starting_lane(pose, np.array(mc.ego_center[:2]), drivable, lanes)
    # what PDM-Closed observed at t0: the objects of the cache's first frame
    at_t0 = tuple(t for t in cache_scene.tracks if np.isfinite(t.states[0]).all())
    scene = ScoringScene(token=token, polygons=cache_scene.polygons, route_lane_ids=cache_scene.route_lane_ids,
                         centerline=cache_scene.centerline, ego=cache_scene.ego, tracks=at_t0,
                         speed_limit_mps=lane.speed_limit_mps)
    planned = plan_reference(PreparedScene.build(scene))
    assert planned.shape == mc.trajectory.shape == (51, 3)
    assert np.abs(planned[:, :2] - mc.trajectory[:, :2]).max() <= TOL_M
    assert np.abs(np.angle(np.exp(1j * (planned[:, 2] - mc.trajectory[:, 2])))).max() <= 1e-9


@pytest.mark.parametrize("name,token", all_scenes())
def test_b_raw_logs_and_map_give_the_caches_contents(name, token):
    raw, mc = scenes(name)[token]
    e, m = raw.ego, mc.ego
    assert (e.time_us, e.vx, e.vy, e.ax, e.ay) == (m.time_us, m.vx, m.vy, m.ax, m.ay)
    assert max(abs(e.x - m.x), abs(e.y - m.y), abs(e.heading - m.heading)) <= 1e-9
    assert raw.route_lane_ids == list(mc.route_lane_ids)
    assert raw.pdm_map.drivable_tokens == list(mc.drivable_tokens)
    assert raw.pdm_map.drivable_layers == list(mc.drivable_layers)
    assert all(shapely.equals_exact(a, b, 1e-9) for a, b in zip(raw.pdm_map.drivable_polygons, mc.drivable_polygons))
    assert raw.centerline.shape == mc.centerline.shape
    assert np.abs(raw.centerline - mc.centerline).max() <= 1e-9
    # the observation: 51 frames, each with NAVSIM's tracks and boxes
    tracks = {t.token: t for t in raw.tracks}
    assert len(mc.observation_tokens) == 51
    for i, (tokens, polys) in enumerate(zip(mc.observation_tokens, mc.observation_polygons)):
        present = sorted(t for t, tr in tracks.items() if np.isfinite(tr.states[i]).all())
        assert present == sorted(tokens), f"frame {i}"
        for tok, poly in zip(tokens, polys):
            tr = tracks[tok]
            s = tr.states[i]
            mine = box_coords(s[None, :2], s[None, 2], tr.length / 2, tr.width / 2)[0, :4]
            assert np.abs(mine - shapely.get_coordinates(poly)[:4]).max() <= 1e-9, f"frame {i}, {tok}"
    # and PDM-Closed's trajectory, planned from the raw inputs
    traj = raw.plan()
    assert np.abs(traj[:, :2] - mc.trajectory[:, :2]).max() <= TOL_M


def _navsim_scores(name: str) -> dict:
    with open(DATA / name / "scores.csv", newline="") as f:
        return {(r["agent"], r["token"]): r for r in csv.DictReader(f) if r["token"] != "average"}


@pytest.mark.parametrize("name", SETS)
def test_c_scores_from_raw_files_equal_navsims(name):
    built = scenes(name)
    scoring = [raw.to_scoring_scene() for raw, _ in built.values()]
    agents = {
        "constant_velocity_agent": {t: {"poses": raw.constant_velocity_poses(), "interval_length": 0.5}
                                    for t, (raw, _) in built.items()},
        "human_agent": {t: {"poses": raw.expert_poses, "interval_length": 0.5} for t, (raw, _) in built.items()},
    }
    ref = _navsim_scores(name)
    columns = {"no_at_fault_collisions": "nc", "drivable_area_compliance": "dac", "ego_progress": "ep",
               "time_to_collision_within_bound": "ttc", "comfort": "comfort",
               "driving_direction_compliance": "ddc", "score": "score"}
    for agent, predictions in agents.items():
        result = PDMScorer().score(scoring, predictions)
        assert len(result.scenes) == len(built)
        for s in result.scenes:
            r = ref[(agent, s.token)]
            assert s.valid and r["valid"] == "True"
            for col, attr in columns.items():
                assert abs(getattr(s, attr) - float(r[col])) <= TOL_SCORE, (agent, s.token, col)
    assert "nuplan" not in sys.modules and "navsim" not in sys.modules


# ---- bad input ------------------------------------------------------------------------------------


def _frames(name="navsim-raw"):
    return log_scenes(next((DATA / name / "navsim_logs" / "synthetic").glob("*.pkl")))[0]


def test_unknown_route_roadblock_is_named():
    frames = [dict(f, roadblock_ids=["1", "999"]) for f in _frames()]
    with pytest.raises(MapError, match="'999'"):
        build_metric_cache(frames, map_api("navsim-raw"), where="log.pkl")


def test_short_window_and_unknown_object_type_are_clear_errors():
    frames = _frames()
    with pytest.raises(DatasetError, match="needs 14 frames, got 5"):
        build_metric_cache(frames[:5], map_api("navsim-raw"), where="log.pkl")
    bad = [dict(f) for f in frames]
    anns = dict(bad[3]["anns"])
    anns["gt_names"] = ["spaceship"] + list(anns["gt_names"][1:])
    bad[3]["anns"] = anns
    with pytest.raises(DatasetError, match=r"log.pkl, frame 3: .*'spaceship'"):
        build_metric_cache(bad, map_api("navsim-raw"), where="log.pkl")


def test_drivable_map_keeps_navsims_order_and_radius():
    api = map_api("navsim-raw-b")
    tokens, layers, _ = drivable_map(api, np.array([331000.0 - 200.0, 4689000.0 - 3.5]), radius=100.0)
    # roadblocks first, then their lanes, then connectors' lanes, then intersections and car parks
    order = [layers.index(k) for k in ("ROADBLOCK", "LANE") if k in layers]
    assert order == sorted(order) and "INTERSECTION" not in layers  # the junction is 190 m away
    assert set(tokens) >= {"1", "2", "11", "12", "21", "22", "6401"}


def test_pdm_closed_map_falls_back_when_the_route_misses_the_ego():
    # the ego on lane 12 with a route that starts one roadblock ahead: the backward BFS links it
    api = map_api("navsim-raw-b")
    pose = np.array([331000.0 - 60.0, 4689000.0 - 5.25, 0.0])
    center = pose[:2] + np.array([1.461, 0.0])
    m = pdm_closed_map(api, pose, center, ["1001", "3"])
    assert m.route_roadblock_ids[:3] == ["1", "1001", "3"]
    assert m.starting_lane.id == "12" and m.speed_limit_mps == pytest.approx(13.41)
    assert np.allclose(m.centerline[0, :2], [331000.0 - 250.0, 4689000.0 - 5.25])


# ---- geovla evaluate on raw NAVSIM data -----------------------------------------------------------


def test_cli_evaluate_scores_raw_navsim_data_like_navsim(tmp_path, capsys):
    from geovla_core.cli.main import main
    from geovla_core.scoring import dump_predictions
    from geovla_core.types import Trajectory

    name = "navsim-raw-b"
    ref = _navsim_scores(name)
    cv = {t: Trajectory(raw.constant_velocity_poses().astype(np.float64), 0.5) for t, (raw, _) in scenes(name).items()}
    dump_predictions(cv, tmp_path / "cv.json")
    for agent, extra in (("human_agent", ["--human"]), ("constant_velocity_agent", ["--predictions", str(tmp_path / "cv.json")])):
        out = tmp_path / f"{agent}.csv"
        assert main(["evaluate", "--metric-cache", str(DATA / name), *extra, "--csv", str(out)]) == 0
        rows = list(csv.DictReader(out.open()))
        assert len(rows) == 20
        for r in rows:
            assert abs(float(r["score"]) - float(ref[(agent, r["token"])]["score"])) <= TOL_SCORE, (agent, r["token"])
    assert "scenes: 20  valid: 20  invalid: 0" in capsys.readouterr().out


def test_raw_data_without_maps_is_a_clear_error(tmp_path, monkeypatch):
    from geovla_plugin_nuplan.raw_scoring import NavsimRawReader

    logs = tmp_path / "navsim_logs" / "synthetic"
    logs.mkdir(parents=True)
    src = next((DATA / "navsim-raw" / "navsim_logs" / "synthetic").glob("*.pkl"))
    (logs / src.name).write_bytes(src.read_bytes())
    monkeypatch.delenv("NUPLAN_MAPS_ROOT", raising=False)
    reader = NavsimRawReader()
    assert reader.can_read(tmp_path) and reader.can_read(logs) and reader.can_read(logs / src.name)
    with pytest.raises(MapError, match="no maps/ folder and NUPLAN_MAPS_ROOT is not set"):
        reader.load(tmp_path)
    monkeypatch.setenv("NUPLAN_MAPS_ROOT", str(DATA / "navsim-raw" / "maps"))
    assert [s.token for s in reader.load(logs / src.name)] == ["f000000000000003"]


def test_red_light_on_a_route_connector_stops_pdm_closed_before_it():
    """NAVSIM's PDM-Closed adds red lights of on-route lane connectors to its forecast as obstacles for the
    IDM (not for the scorer); a green light or a red one off the route changes nothing."""
    api = map_api("navsim-raw-b")
    frames = log_scenes(next((DATA / "navsim-raw-b" / "navsim_logs" / "synthetic").glob("*00032_00033.pkl")))[0]
    free = build_metric_cache(frames, api).plan()  # S -> N straight through connector 2012 at 10 m/s
    connector = api.connectors["2012"].polygon
    assert free[-1, 1] > connector.bounds[3]  # it crosses the junction
    red = build_metric_cache([dict(f, traffic_lights=[(2012, True)]) for f in frames], api)
    assert red.red_light_ids == ["2012"]
    stopped = red.plan()
    gap = shapely.distance(connector, shapely.points(stopped[:, :2])).min()
    assert stopped[-1, 1] < connector.bounds[1] and 5.0 < gap < 8.0  # rear axle 6.5 m short: bumper 2.5 m
    for lights in ([(2012, False)], [(2001, True)]):
        other = build_metric_cache([dict(f, traffic_lights=lights) for f in frames], api)
        assert other.red_light_ids == [] and np.array_equal(other.plan(), free)
