"""NAVSIM v1.1 metric caches written by NAVSIM's own code, read without nuplan/navsim and scored."""

from __future__ import annotations

import csv
import gzip
import json
import lzma
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from geovla_adapter_navsim.metric_cache import MetricCacheError, cache_files, iter_metric_cache, read_metric_cache

DATA = Path(__file__).resolve().parent / "data" / "navsim-metric-cache"
CACHE, SUBMISSION, SCORES = DATA / "metric_cache", DATA / "submission.pkl", DATA / "scores.csv"
FIXTURE_SCENES = Path(__file__).resolve().parents[3] / "tests" / "data" / "navsim-fixtures" / "scenes.jsonl.gz"
METRICS = {"nc": "no_at_fault_collisions", "dac": "drivable_area_compliance", "ttc": "time_to_collision_within_bound",
           "comfort": "comfort", "ep": "ego_progress", "score": "score"}

# runs `geovla evaluate` in a fresh interpreter where importing nuplan or navsim raises, then checks that
# no such module is loaded at all
_CHILD = r"""
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("nuplan", "navsim"):
            raise ImportError(f"test: import of {name} attempted")
sys.meta_path.insert(0, Block())
from geovla_core.cli.main import main
rc = main(sys.argv[1:])
bad = sorted(m for m in sys.modules if m.split(".")[0] in ("nuplan", "navsim"))
assert not bad, bad
sys.exit(rc)
"""


def _evaluate(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-c", _CHILD, "evaluate", *args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=300)


def test_every_scene_scored_through_the_cli_equals_navsims_scores(tmp_path: Path):
    out = tmp_path / "scores.csv"
    r = _evaluate("--metric-cache", str(CACHE), "--predictions", str(SUBMISSION), "--csv", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    ours = {row["token"]: row for row in csv.DictReader(open(out))}
    navsim = {row["token"]: row for row in csv.DictReader(open(SCORES)) if row["token"] != "average"}
    assert len(navsim) == 60 and set(ours) == set(navsim)
    worst = {k: 0.0 for k in METRICS}
    for token, ref in navsim.items():
        assert ours[token]["valid"] == "1" and ref["valid"] == "True", token
        for ours_key, navsim_key in METRICS.items():
            diff = abs(float(ours[token][ours_key]) - float(ref[navsim_key]))
            worst[ours_key] = max(worst[ours_key], diff)
            # measured: 12 of 420 values off, max 8.2e-15 (EP); 1e-9 leaves room for another CPU's libm and still
            # catches a sampling error like the 9.4e-8 off-grid one (docs/experiments/2026-12-24-navsim-precision.md)
            assert diff <= 1e-9, (token, ours_key, ours[token][ours_key], ref[navsim_key])
    # the reported mean is NAVSIM's "average" row
    average = next(row for row in csv.DictReader(open(SCORES)) if row["token"] == "average")
    assert "44.0" in r.stdout and abs(float(average["score"]) - 0.44014798694634677) < 1e-12
    assert np.mean([float(ours[t]["score"]) for t in navsim]) == pytest.approx(float(average["score"]), abs=1e-9)


def test_no_nuplan_or_navsim_module_is_imported_by_the_readers():
    code = _CHILD.split("from geovla_core.cli.main")[0] + (
        "from geovla_adapter_navsim.metric_cache import load_metric_cache\n"
        "from geovla_adapter_navsim.submission import read_submission, write_submission\n"
        f"s = load_metric_cache({str(CACHE)!r}); p = read_submission({str(SUBMISSION)!r})\n"
        "import tempfile, os; write_submission(p, os.path.join(tempfile.mkdtemp(), 's.pkl'))\n"
        "assert len(s) == 60 and len(p) == 60\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('nuplan', 'navsim')); assert not bad, bad\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr


def test_cache_contents_equal_the_scenes_navsim_cached():
    """The caches were made from the fixture scenes: reading them back gives those scenes' values."""
    with gzip.open(FIXTURE_SCENES, "rt") as f:
        records = {json.loads(line)["scene"]["id"]: json.loads(line)["scene"] for line in f if line.strip()}
    caches = list(iter_metric_cache(CACHE))
    assert len(caches) == 60 and {c.token for c in caches} == set(records)
    for c in caches:
        rec = records[c.token]
        assert c.log_name == "navsim-ref-seed1" and c.scenario_type == "unknown"
        e = rec["ego"]
        assert (c.ego.x, c.ego.y, c.ego.heading) == pytest.approx((e["x"], e["y"], e["heading"]), abs=1e-9)
        assert (c.ego.vx, c.ego.vy, c.ego.ax, c.ego.ay) == pytest.approx((e["vx"], e["vy"], e["ax"], e["ay"]), abs=1e-12)
        assert c.ego.time_us == e["time_us"]
        np.testing.assert_allclose(c.centerline, rec["centerline"], atol=1e-12)
        assert list(c.route_lane_ids) == rec["route_lane_ids"]
        np.testing.assert_allclose(c.trajectory, np.asarray(rec["reference_trajectory"])[:, :3], atol=1e-9)
        assert len(c.observation_tokens) == 51
        # the drivable map: every polygon but the roadblock connectors, within 100 m
        ids = {p["id"]: p for p in rec["map"]["polygons"]}
        assert set(c.drivable_tokens) <= set(ids)
        assert all(ids[t]["layer"] == layer for t, layer in zip(c.drivable_tokens, c.drivable_layers))
        scene = c.to_scoring_scene()
        tracks = {t["track_token"]: t for t in rec["tracks"]}
        assert {t.token for t in scene.tracks} == set(tracks)
        for t in scene.tracks:
            ref = tracks[t.token]
            assert t.type == ref["type"] and t.length == pytest.approx(ref["length"])
            present = [i for i, s in enumerate(ref["states"]) if s is not None]
            assert np.flatnonzero(np.isfinite(t.states[:, 0])).tolist() == present
            want = np.array([ref["states"][i][:3] for i in present])
            got = t.states[present, :3]
            got[:, 2] = np.angle(np.exp(1j * (got[:, 2] - want[:, 2]))) + want[:, 2]
            np.testing.assert_allclose(got, want, atol=1e-9)


def test_metadata_rows_resolve_when_the_cache_is_moved(cache_copy: Path):
    files = cache_files(cache_copy)
    assert len(files) == 60 and all(f.is_file() and str(f).startswith(str(cache_copy)) for _, f in files)
    assert files[0][0] == "s1_000_reverse_intersection"
    # without metadata the folder layout is enough
    for f in (cache_copy / "metadata").glob("*.csv"):
        f.unlink()
    assert [t for t, _ in cache_files(cache_copy)] == [t for t, _ in files]


def test_a_row_naming_a_missing_file_is_an_error_with_the_line(cache_copy: Path):
    csv_file = next((cache_copy / "metadata").glob("*.csv"))
    with open(csv_file, "a") as f:
        f.write("metric_cache/navsim-ref-seed1/unknown/s1_999_gone/metric_cache.pkl\n")
    with pytest.raises(MetricCacheError, match=r"metric_cache_metadata_node_0\.csv:62: cache file .*s1_999_gone"):
        cache_files(cache_copy)


def test_a_cache_written_by_several_nodes_lists_every_nodes_scenes(cache_copy: Path):
    """NAVSIM's caching writes one metadata CSV per node (NODE_RANK); its loader reads only one of them."""
    single = cache_files(cache_copy)
    node0 = cache_copy / "metadata" / "metric_cache_metadata_node_0.csv"
    header, *rows = node0.read_text().splitlines()
    node0.write_text("\n".join([header, *rows[:25]]) + "\n")
    node1 = cache_copy / "metadata" / "metric_cache_metadata_node_1.csv"
    node1.write_text("\n".join([header, *rows[25:]]) + "\n")
    assert cache_files(cache_copy) == single  # all 60, in the same order
    # nodes that each cached the same scenes list the same files: read once
    node1.write_text("\n".join([header, *rows[20:]]) + "\n")
    assert cache_files(cache_copy) == single
    # the same token for another file is ambiguous: an error naming both places
    token = Path(rows[10]).parent.name  # node 0's line 12
    other = cache_copy / "another-log" / "unknown" / token / "metric_cache.pkl"
    other.parent.mkdir(parents=True)
    other.write_bytes((cache_copy.parent / rows[10]).read_bytes())
    moved = f"metric_cache/another-log/unknown/{token}/metric_cache.pkl"
    node1.write_text("\n".join([header, moved, *rows[25:]]) + "\n")
    with pytest.raises(MetricCacheError, match=rf"node_1\.csv:2: token '{token}' listed twice \(first at "
                                               rf"\S*node_0\.csv:12\)$"):
        cache_files(cache_copy)


class _Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned",))


def _bad_cache(cache: Path, payload: bytes) -> Path:
    target = cache / "navsim-ref-seed1" / "unknown" / "s1_005_collide_front_moving_straight" / "metric_cache.pkl"
    assert target.is_file()
    target.write_bytes(payload)
    return target


def test_a_class_outside_the_allow_list_is_refused_by_the_cli_in_one_line(cache_copy: Path, tmp_path: Path):
    target = _bad_cache(cache_copy, lzma.compress(pickle.dumps({"x": _Evil()}, protocol=5), preset=0))
    r = _evaluate("--metric-cache", str(cache_copy), "--predictions", str(SUBMISSION), cwd=tmp_path)
    assert r.returncode == 1 and "pwned" not in r.stdout
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert str(target) in err and f"{os.system.__module__}.system" in err and "refused" in err


def test_truncated_lzma_is_a_one_line_error_naming_the_file(cache_copy: Path, tmp_path: Path):
    target = cache_copy / "navsim-ref-seed1" / "unknown" / "s1_005_collide_front_moving_straight" / "metric_cache.pkl"
    _bad_cache(cache_copy, target.read_bytes()[:5000])
    r = _evaluate("--metric-cache", str(cache_copy), "--predictions", str(SUBMISSION), cwd=tmp_path)
    err = r.stderr.strip()
    assert r.returncode == 1 and len(err.splitlines()) == 1, err
    assert str(target) in err and "truncated or corrupt xz stream" in err


def test_a_pickle_of_the_wrong_shape_names_file_and_field(cache_copy: Path):
    # a well-formed pickle of allowed classes, but not a MetricCache
    target = _bad_cache(cache_copy, lzma.compress(pickle.dumps({"not": "a cache"}, protocol=5)))
    with pytest.raises(MetricCacheError, match=rf"{target}: MetricCache: expected a MetricCache, got dict"):
        read_metric_cache(target)


def test_missing_cache_folder_and_unknown_layout(tmp_path: Path):
    r = _evaluate("--metric-cache", str(tmp_path / "nope"), "--predictions", str(SUBMISSION), cwd=tmp_path)
    assert r.returncode == 1 and "no such file or directory" in r.stderr
    r = _evaluate("--metric-cache", str(tmp_path), "--predictions", str(SUBMISSION), cwd=tmp_path)
    assert r.returncode == 1 and "recognises this as a scene cache" in r.stderr and "metadata/*.csv" in r.stderr
    r = _evaluate("--metric-cache", str(CACHE), "--human", cwd=tmp_path)
    assert r.returncode == 1 and "holds no logged expert trajectory" in r.stderr


def test_red_light_polygons_and_collided_tracks_are_left_out_as_navsim_skips_them():
    """NAVSIM's NC and TTC skip tokens containing the observation's red-light token and the tracks in
    _collided_track_ids; a cache holding them scores as one without them."""
    import shapely

    from geovla_adapter_navsim.allowlist import METRIC_CACHE_GLOBALS
    from geovla_adapter_navsim.metric_cache import _Reader
    from geovla_adapter_navsim.submission import read_submission
    from geovla_core.io import safe_load
    from geovla_core.scoring import PDMScorer

    token = "s1_005_collide_front_moving_straight"
    path = CACHE / "navsim-ref-seed1" / "unknown" / token / "metric_cache.pkl"
    plain = read_metric_cache(path)
    root = safe_load(path, METRIC_CACHE_GLOBALS)
    obs = root.state["observation"]
    ex, ey = plain.ego_center[:2]
    for m in obs.state["_occupancy_maps"]:  # a red light right over the ego's path, in every frame
        m.args[0].append("red_light_lane_7")
        m.args[1].append(shapely.box(ex - 5, ey - 5, ex + 60, ey + 5))
    first = next(t for ts in plain.observation_tokens for t in ts)
    obs.state["_collided_track_ids"] = [first]
    cache = _Reader(path).metric_cache(root, token, "log", "unknown")
    assert all("red_light" not in t and t != first for ts in cache.observation_tokens for t in ts)
    assert first not in {t.token for t in cache.to_scoring_scene().tracks}
    # the red light alone changes nothing: NAVSIM's score for this scene
    obs.state["_collided_track_ids"] = []
    cache = _Reader(path).metric_cache(root, token, "log", "unknown")
    pred = {token: read_submission(SUBMISSION)[token]}
    score = PDMScorer().score([cache.to_scoring_scene()], pred).scenes[0]
    ref = next(r for r in csv.DictReader(open(SCORES)) if r["token"] == token)
    assert score.score == pytest.approx(float(ref["score"]), abs=1e-9)
    assert score.nc == float(ref["no_at_fault_collisions"])
