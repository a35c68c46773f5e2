"""Issue 18 item 18: the quickstart pipeline at a tiny size (40 generated scenes, one epoch each stage),
and its table recomputed from the per-scene scores it wrote (results.json, table.txt, per_scene/*.csv)."""

from __future__ import annotations

import csv
import json
import re

import numpy as np
import pytest

pytestmark = pytest.mark.requires_plugins("hf", "dynvla", "recogdrive")  # the quickstart's backbone and planners

from geovla_core.quickstart import load_quickstart_config, run_quickstart
from geovla_core.quickstart.report import COLUMNS

TINY = ["scenes.n=40", "scenes.include_logged=false", "scenes.workers=1", "eval.max_scenes=10",
        "eval.same_map_scenes=8", "eval.figures=0", "qa.n=25", "backbone.tokenizer_corpus=40",
        "pretrain.epochs=1", "pretrain.data.eval_size=8", "finetune.epochs=1"]


def _slug(method):
    return re.sub(r"[^A-Za-z0-9]+", "_", method).strip("_").lower()


def _per_scene(path):
    rows = list(csv.DictReader(path.open()))
    valid = [r for r in rows if r["valid"] == "1"]
    return rows, valid


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("quickstart")
    result = run_quickstart(load_quickstart_config(None, [*TINY, f"output_dir={out}"]), log=lambda s: None)
    return out, result


@pytest.mark.parametrize("table, csv_dir", [("rows", "per_scene"), ("same_map_rows", "eval_same_maps/per_scene")])
def test_every_number_comes_from_the_per_scene_scores(run, table, csv_dir):
    out, _ = run
    results = json.loads((out / "results.json").read_text())
    rows = results[table]
    methods = [r["method"] for r in rows]
    assert methods[:2] == ["Expert (logged / IDM)", "Constant velocity"]
    assert {"ReCogDrive", "ReCogDrive + Geo-VLA", "DynVLA", "DynVLA + Geo-VLA"} <= set(methods)
    per_scene = {m: _per_scene(out / csv_dir / f"{_slug(m)}.csv") for m in methods}
    tokens = [r["token"] for r in per_scene["Constant velocity"][0]]
    for row in rows:
        all_rows, valid = per_scene[row["method"]]
        assert [r["token"] for r in all_rows] == tokens  # every method on the same scenes
        assert row["n_scenes"] == len(all_rows) and row["n_valid"] == len(valid)
        for _, key in COLUMNS:
            assert row[key] == pytest.approx(np.mean([float(r[key]) for r in valid]), abs=1e-12), (row["method"], key)
        assert row["score_all_scenes"] == pytest.approx(sum(float(r["score"]) for r in valid) / len(all_rows))
    cv = {r["token"]: float(r["score"]) for r in per_scene["Constant velocity"][1]}
    for row in rows:
        if "pdms_minus_constant_velocity" in row:
            mine = {r["token"]: float(r["score"]) for r in per_scene[row["method"]][1]}
            both = [t for t in tokens if t in mine and t in cv]
            d = row["pdms_minus_constant_velocity"]
            assert d["mean"] == pytest.approx(np.mean([mine[t] - cv[t] for t in both]), abs=1e-12)
            assert d["ci95"][0] <= d["mean"] <= d["ci95"][1]


def test_printed_table_matches_results(run):
    out, result = run
    results = json.loads((out / "results.json").read_text())
    same_text, held_text = (out / "table.txt").read_text().split("\n\n")
    assert same_text.startswith("New scenes on the training maps") and held_text.startswith("Maps held out")
    for rows, text in ((results["same_map_rows"], same_text), (results["rows"], held_text)):
        for row in rows:
            cells = [f"{100 * row[key]:.{1 if key == 'score' else 2}f}" for _, key in COLUMNS]
            line = next(ln for ln in text.splitlines() if ln.startswith(row["method"] + "  "))
            assert line[len(row["method"]):].split()[:6] == cells, row["method"]
            assert f"{row['n_valid']}/{row['n_scenes']}" in line
    assert result.eval_scenes == results["rows"][0]["n_scenes"]
    assert results["stage1"]["steps"] >= 1 and "i2t_acc" in results["stage1"]["after"]
