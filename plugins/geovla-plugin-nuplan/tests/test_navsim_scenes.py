"""OpenScene/NAVSIM logs -> geovla scenes: NAVSIM's scene semantics, the allow-listed log unpickler,
clear errors for missing blobs and map locations."""

from __future__ import annotations

import io
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import openscene_writer
from geovla_core.errors import DatasetError, MapError
from geovla_core.io import PickleRefusedError
from geovla_plugin_nuplan.navsim_scenes import iter_navsim_scenes
from geovla_plugin_nuplan.openscene import frame_pose, read_log, scene_windows

DATA = Path(__file__).resolve().parent / "data"
RAW_LOG = "2021.01.01.00.00.00_veh-00_00000_00001"


@pytest.fixture(scope="module")
def navsim_root(tmp_path_factory) -> Path:
    return openscene_writer.write_dataset(tmp_path_factory.mktemp("navsim"), n_logs=2, n_frames=28)


def test_reference_log_gives_navsims_scene(tmp_path) -> None:
    """navsim-raw: one 14-frame log = one scene, token of frame 3, the metric cache's route lanes."""
    recs = list(iter_navsim_scenes(DATA / "navsim-raw", "synthetic"))
    assert [r.scene.token for r in recs] == ["f000000000000003"]
    rec = recs[0]
    sc = rec.scene
    frames = read_log(DATA / "navsim-raw" / "navsim_logs" / "synthetic" / f"{RAW_LOG}.pkl")
    np.testing.assert_allclose(sc.ego_pose, frame_pose(frames[3]))
    # history = frames 0..3 and expert = frames 4..11 in the current ego frame (heading 0 here: world offsets)
    world = np.stack([frame_pose(f) for f in frames])
    np.testing.assert_allclose(sc.history[:, :2], world[:4, :2] - world[3, :2], atol=1e-9)
    np.testing.assert_allclose(sc.expert.poses[:, :2], world[4:12, :2] - world[3, :2], atol=1e-9)
    assert sc.ego_state.velocity == (10.0, 0.0) and sc.command.name == "STRAIGHT"
    assert sorted(sc.route.lane_ids) == ["10", "11", "20", "21", "30", "31"]  # NAVSIM's route_lane_ids (README)
    assert sc.meta["roadblock_ids"] == ["1", "2", "3"] and sc.meta["log_name"] == RAW_LOG
    # four tracks over 5 s at 10 Hz; the lead car 25 m ahead of the rear axle doing 4 m/s
    assert sc.agents.num_agents == 4 and sc.agents.num_frames == 51
    lead = list(sc.agents.types).index("vehicle")
    boxes = np.asarray(frames[3]["anns"]["gt_boxes"])
    np.testing.assert_allclose(sc.agents.poses[0, lead, :2] - sc.ego_pose[:2], boxes[lead, :2], atol=1e-9)
    np.testing.assert_allclose(sc.agents.velocity[0, lead], [4.0, 0.0])
    # the real CAM_F0 frame, byte for byte
    blob = DATA / "navsim-raw" / "sensor_blobs" / "synthetic" / RAW_LOG / "CAM_F0" / "f000000000000003.jpg"
    assert rec.image_bytes == blob.read_bytes()
    np.testing.assert_array_equal(sc.image, np.asarray(Image.open(blob).convert("RGB")))


def test_written_logs_windows_and_agents(navsim_root) -> None:
    recs = list(iter_navsim_scenes(navsim_root, "mini"))
    # 28 frames per log -> two non-overlapping 14-frame scenes each, tokens of frames 3 and 17
    assert [r.scene.token for r in recs] == ["a000000000000003", "a000000000000011", "b000000000000003", "b000000000000011"]
    sc = recs[0].scene
    np.testing.assert_allclose(sc.history[:, 0], [-9.0, -6.0, -3.0, 0.0])       # 6 m/s, 0.5 s apart
    np.testing.assert_allclose(sc.expert.poses[:, 0], 3.0 * np.arange(1, 9))
    tracks = sc.agents
    i_late = tracks.ids.index("late")
    assert not tracks.valid[:15, i_late].any() and tracks.valid[15:, i_late].all()  # appears at frame 6 = +1.5 s
    i_lead = tracks.ids.index("lead")
    # lead: 20 m ahead at t 0, 6 m/s -> 26 m ahead of the t=0 ego at 1 s; linear interpolation between frames
    np.testing.assert_allclose(tracks.poses[10, i_lead, :2] - sc.ego_pose[:2], [26.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(tracks.poses[3, i_lead, 0] - sc.ego_pose[0], 21.8, atol=1e-9)
    # overlapping windows (frame_interval 1) and NAVSIM's has_route filter
    assert len(list(iter_navsim_scenes(navsim_root, "mini", frame_interval=1))) == 2 * (28 - 14 + 1)
    frames = read_log(sorted((navsim_root / "navsim_logs" / "mini").glob("*.pkl"))[0])
    frames[3]["roadblock_ids"] = []
    assert [w.token for w in scene_windows(frames)] == ["a000000000000011"]
    assert len(scene_windows(frames, has_route=False)) == 2
    only = list(iter_navsim_scenes(navsim_root, "mini", tokens=["b000000000000011"]))
    assert [r.scene.token for r in only] == ["b000000000000011"]


class _Foreign:
    pass


def test_pickle_naming_a_class_outside_the_allow_list_is_refused(tmp_path) -> None:
    import datetime

    frames = openscene_writer.make_frames("log", n_frames=14)
    frames[0]["extra"] = datetime.date(2021, 1, 1)
    path = tmp_path / "navsim_logs" / "mini" / "log.pkl"
    path.parent.mkdir(parents=True)
    path.write_bytes(pickle.dumps(frames, protocol=4))
    with pytest.raises(PickleRefusedError, match=r"refused to unpickle datetime\.date") as err:
        read_log(path)
    assert str(path) in str(err.value)
    # a payload that would run a command is refused by name and never runs it
    marker = tmp_path / "ran"
    evil = (b"\x80\x04\x95\x00\x00\x00\x00\x00\x00\x00\x00\x8c\x02os\x94\x8c\x06system\x94\x93\x94"
            + pickle.dumps(f"touch {marker}", protocol=4)[2:-1] + b"\x85\x94R\x94.")
    path.write_bytes(evil)
    with pytest.raises(PickleRefusedError, match=r"os\.system|posix\.system"):
        read_log(path)
    assert not marker.exists()
    # and through the CLI: one line, no traceback
    r = subprocess.run([sys.executable, "-m", "geovla_core", "scenes", "build", "--source", "navsim", "--data",
                        str(tmp_path), "--split", "mini", "--out", str(tmp_path / "out")], capture_output=True, text=True)
    assert r.returncode != 0 and "refused to unpickle" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()


def test_bad_log_fields_are_named(tmp_path) -> None:
    frames = openscene_writer.make_frames("log", n_frames=14)
    del frames[5]["ego2global_rotation"]
    path = tmp_path / "log.pkl"
    path.write_bytes(pickle.dumps(frames, protocol=4))
    with pytest.raises(DatasetError, match=r"log\.pkl: frame 5: missing field 'ego2global_rotation'"):
        read_log(path)
    path.write_bytes(pickle.dumps(frames, protocol=4)[:200])
    with pytest.raises(DatasetError, match="truncated or corrupt"):
        read_log(path)


def test_missing_sensor_blob_is_a_clear_error(tmp_path) -> None:
    root = openscene_writer.write_dataset(tmp_path / "d", n_logs=1, n_frames=14)
    blob = next((root / "sensor_blobs" / "mini").rglob("a000000000000003.jpg"))
    blob.unlink()
    with pytest.raises(DatasetError, match=r"token a000000000000003: missing sensor blob .*CAM_F0/a000000000000003\.jpg"):
        list(iter_navsim_scenes(root, "mini"))
    r = subprocess.run([sys.executable, "-m", "geovla_core", "scenes", "build", "--source", "navsim", "--data",
                        str(root), "--split", "mini", "--out", str(tmp_path / "out")], capture_output=True, text=True)
    assert r.returncode != 0 and "missing sensor blob" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists() and not (tmp_path / "out.partial").exists()


def test_missing_map_location_is_a_clear_error(tmp_path) -> None:
    root = openscene_writer.write_dataset(tmp_path / "d", n_logs=1, n_frames=14)
    log = next((root / "navsim_logs" / "mini").glob("*.pkl"))
    frames = openscene_writer.make_frames(log.stem, n_frames=14, location="us-xx-nowhere")
    log.write_bytes(pickle.dumps(frames, protocol=4))
    with pytest.raises(MapError, match="unknown map location 'us-xx-nowhere' \\(known: us-ma-boston\\)"):
        list(iter_navsim_scenes(root, "mini"))
    (root / "maps" / "us-ma-boston" / "9.12.1817" / "map.gpkg").unlink()
    frames = openscene_writer.make_frames(log.stem, n_frames=14)
    log.write_bytes(pickle.dumps(frames, protocol=4))
    with pytest.raises(MapError, match="map file of location 'us-ma-boston' \\(version 9.12.1817\\) is missing"):
        list(iter_navsim_scenes(root, "mini"))
    with pytest.raises(DatasetError, match="no such log folder"):
        list(iter_navsim_scenes(root, "trainval"))


def test_reference_set_b_all_scenes() -> None:
    recs = list(iter_navsim_scenes(DATA / "navsim-raw-b", "synthetic"))
    assert len(recs) == 20
    by = {r.scene.token: r.scene for r in recs}
    assert by["b000001800000003"].command.name == "LEFT" and by["b000001900000003"].command.name == "RIGHT"
    assert by["b000002700000003"].agents.num_agents == 2
    # the route of the left turn W->N goes through connector 2003 (roadblock connector 1002)
    route = by["b000001800000003"].route
    assert "2003" in route.lane_ids and "2001" not in route.lane_ids


def test_navsim_scene_filter_yaml_and_token_list(navsim_root, tmp_path) -> None:
    """NAVSIM's scene-filter YAML (navtrain.yaml's fields) and a plain token list pick windows by token."""
    from geovla_plugin_nuplan.plugin import NavsimSceneSource

    yaml = tmp_path / "navtrain.yaml"
    yaml.write_text("_target_: navsim.common.dataclasses.SceneFilter\n_convert_: all\nnum_history_frames: 4\n"
                    "num_future_frames: 10\nframe_interval: 1\nhas_route: true\nmax_scenes: null\n"
                    "log_names: ['2021.01.01.00.00.00_veh-00_00001_00002']\n"
                    "tokens: ['b000000000000005', 'b000000000000009', 'a000000000000005']\n")
    got = [r.scene.token for r in NavsimSceneSource().scenes(navsim_root, "mini", scene_filter=yaml)]
    assert got == ["b000000000000005", "b000000000000009"]  # log a is not in log_names
    txt = tmp_path / "tokens.txt"
    txt.write_text("a000000000000005\n\nb00000000000000c\n")
    got = [r.scene.token for r in NavsimSceneSource().scenes(navsim_root, "mini", scene_filter=txt)]
    assert got == ["a000000000000005", "b00000000000000c"]  # frame_interval 1 with a token list
    bad = tmp_path / "bad.yaml"
    bad.write_text("num_history_frames: 2\n")
    with pytest.raises(DatasetError, match="num_history_frames must be 4"):
        list(NavsimSceneSource().scenes(navsim_root, "mini", scene_filter=bad))


@pytest.mark.parametrize("name", ["navsim-raw", "navsim-raw-b"])
def test_agents_and_route_are_navsims_observation(name) -> None:
    """The scenes' 51-frame agents and route lanes equal what NAVSIM's metric caching builds from the same
    raw files (the raw-metric-cache rebuild, itself checked against NAVSIM's own caches in
    test_raw_metric_cache.py): box centres, velocities and validity of every track."""
    from geovla_plugin_nuplan.map_api import MapAPI
    from geovla_plugin_nuplan.nuplan_map import read_nuplan_layers
    from geovla_plugin_nuplan.raw_metric_cache import build_metric_cache

    root = DATA / name
    api = MapAPI(read_nuplan_layers(root / "maps" / "us-ma-boston" / "9.12.1817" / "map.gpkg"))
    scenes = {r.scene.token: r.scene for r in iter_navsim_scenes(root, "synthetic")}
    checked = 0
    for log in sorted((root / "navsim_logs" / "synthetic").glob("*.pkl")):
        for window in scene_windows(read_log(log), log):
            raw = build_metric_cache(window.frames, api, str(log))
            sc = scenes[window.token]
            assert sc.route.lane_ids == tuple(raw.route_lane_ids)
            np.testing.assert_allclose(sc.route.centerline, raw.centerline[:, :2], atol=1e-9)
            assert sc.agents.num_agents == len(raw.tracks)
            for track in raw.tracks:
                i = sc.agents.ids.index(track.token)
                ok = ~np.isnan(track.states[:, 0])
                np.testing.assert_array_equal(sc.agents.valid[:, i], ok)
                np.testing.assert_allclose(sc.agents.poses[ok, i, :2], track.states[ok, :2], atol=1e-9)
                np.testing.assert_allclose(sc.agents.velocity[ok, i], track.states[ok, 3:5], atol=1e-9)
                assert np.allclose(np.cos(sc.agents.poses[ok, i, 2] - track.states[ok, 2]), 1.0)
                checked += 1
    assert checked == {"navsim-raw": 4, "navsim-raw-b": 23}[name]  # tracks over all scenes


def test_holdout_split_and_cli_limit(navsim_root, tmp_path) -> None:
    """--holdout names NAVSIM splits whose scenes are held out; Geo-QA (train scenes only) then has none."""
    from geovla_core.cli.main import main

    out = tmp_path / "held"
    assert main(["scenes", "build", "--source", "navsim", "--data", str(navsim_root), "--split", "mini",
                 "--holdout", "mini", "--n", "3", "--out", str(out)]) == 0
    import json

    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["num_scenes"] == 3 and manifest["counts"]["split"] == {"holdout": 3}
    assert main(["qa", "build", "--scenes", str(out), "--out", str(tmp_path / "qa"), "--n", "5"]) != 0


def test_past_agents_are_the_history_frames_annotations() -> None:
    """``Scene.past_agents``: the boxes of history frames 3, 2, 1, 0 (backwards, 0.5 s apart) in the world frame."""
    sc = list(iter_navsim_scenes(DATA / "navsim-raw", "synthetic"))[0].scene
    frames = read_log(DATA / "navsim-raw" / "navsim_logs" / "synthetic" / f"{RAW_LOG}.pkl")
    past = sc.past_agents
    assert past.num_frames == 4 and past.interval_s == 0.5
    np.testing.assert_allclose(past.poses[0], sc.agents.poses[0, [sc.agents.ids.index(i) for i in past.ids]],
                               atol=1e-9)
    for k in range(4):
        f = frames[3 - k]
        ego = frame_pose(f)
        boxes = np.asarray(f["anns"]["gt_boxes"], dtype=np.float64)
        for j, tok in enumerate(f["anns"]["track_tokens"]):
            a = past.ids.index(str(tok))
            assert past.valid[k, a]
            c, s = np.cos(ego[2]), np.sin(ego[2])
            want = [c * boxes[j, 0] - s * boxes[j, 1] + ego[0], s * boxes[j, 0] + c * boxes[j, 1] + ego[1]]
            np.testing.assert_allclose(past.poses[k, a, :2], want, atol=1e-9)
    np.testing.assert_allclose(sc.agents_at(-1.0)[0], past.poses[2][past.valid[2]])
