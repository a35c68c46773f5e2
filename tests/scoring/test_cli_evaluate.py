"""``geovla evaluate`` on fixture scenes: the paper's table, the per-scene CSV, clear errors."""

from __future__ import annotations

import csv
import gzip
import json

import numpy as np
import pytest

from geovla_core.cli.main import main
from geovla_core.scoring import dump_predictions, load_predictions
from geovla_core.types import Trajectory

from .conftest import DATA


@pytest.fixture()
def scene_file(tmp_path):
    with gzip.open(DATA / "scenes.jsonl.gz", "rt", encoding="utf-8") as f:
        lines = [next(f) for _ in range(4)]
    path = tmp_path / "scenes.jsonl"
    path.write_text("".join(lines), encoding="utf-8")
    recs = [json.loads(line) for line in lines]
    return path, recs


def test_evaluate_prints_table_and_writes_csv(scene_file, tmp_path, capsys):
    path, recs = scene_file
    preds = {r["scene"]["id"]: Trajectory(np.array(r["scene"]["agent_trajectory"]), 0.5) for r in recs}
    pred_file = tmp_path / "preds.json"
    dump_predictions(preds, pred_file)
    out_csv = tmp_path / "out.csv"
    assert main(["evaluate", "--scenes", str(path), "--predictions", str(pred_file), "--csv", str(out_csv)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split() == ["NC", "DAC", "TTC", "C", "EP", "PDMS"]
    expected = [r["navsim"] for r in recs]
    values = out[1].split()
    assert values[0] == f"{100 * np.mean([e['no_at_fault_collisions'] for e in expected]):.2f}"
    assert values[-1] == f"{100 * np.mean([e['score'] for e in expected]):.1f}"
    rows = list(csv.DictReader(out_csv.open()))
    assert [r["token"] for r in rows] == list(preds)
    assert [float(r["score"]) for r in rows] == pytest.approx([e["score"] for e in expected], abs=1e-12)


def test_evaluate_jsonl_predictions_and_missing_scene(scene_file, tmp_path, capsys):
    path, recs = scene_file
    pred_file = tmp_path / "preds.jsonl"
    lines = [json.dumps({"token": r["scene"]["id"], "poses": r["scene"]["agent_trajectory"], "interval_length": 0.5})
             for r in recs[:3]]
    pred_file.write_text("\n".join(lines) + "\n")
    assert set(load_predictions(pred_file)) == {r["scene"]["id"] for r in recs[:3]}
    assert main(["evaluate", "--scenes", str(path), "--predictions", str(pred_file), "--json",
                 "--allow-invalid"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_invalid"] == 1 and summary["invalid"][0][1] == "no prediction for this scene"


def test_evaluate_errors_are_one_sentence(scene_file, tmp_path, capsys):
    path, _ = scene_file
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"token": "a", "poses": [[0, 0, 0]]}\n{"token": "a", "poses": [[0, 0, 0]]}\n')
    assert main(["evaluate", "--scenes", str(path), "--predictions", str(bad)]) == 1
    assert "bad.jsonl:2: duplicate prediction for scene token 'a'" in capsys.readouterr().err
    unknown = tmp_path / "unknown.json"
    unknown.write_text(json.dumps({"nope": {"poses": [[1, 0, 0]] * 8}}))
    assert main(["evaluate", "--scenes", str(path), "--predictions", str(unknown)]) == 1
    assert "unknown scene tokens" in capsys.readouterr().err
