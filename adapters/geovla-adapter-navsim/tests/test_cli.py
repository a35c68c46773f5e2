"""geovla predictions -> ``geovla-navsim submission`` -> ``geovla evaluate --metric-cache``: NAVSIM's scores."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from geovla_adapter_navsim.cli import main as navsim_main
from geovla_adapter_navsim.submission import read_submission, read_submission_header
from geovla_core.cli.main import main as geovla_main
from geovla_core.scoring import dump_predictions

DATA = Path(__file__).resolve().parent / "data" / "navsim-metric-cache"


def test_predictions_json_to_submission_and_back_to_navsims_scores(tmp_path: Path, capsys):
    preds = read_submission(DATA / "submission.pkl")
    dump_predictions(preds, tmp_path / "preds.json")
    sub = tmp_path / "submission.pkl"
    assert navsim_main(["submission", str(tmp_path / "preds.json"), "-o", str(sub), "--team-name", "t",
                        "--authors", "a", "b", "--country", "c"]) == 0
    assert read_submission_header(sub)["country / region"] == "c"
    out = tmp_path / "scores.csv"
    assert geovla_main(["evaluate", "--metric-cache", str(DATA / "metric_cache"), "--predictions", str(sub),
                        "--csv", str(out)]) == 0
    ours = {r["token"]: r for r in csv.DictReader(open(out))}
    for ref in csv.DictReader(open(DATA / "scores.csv")):
        if ref["token"] != "average":
            assert float(ours[ref["token"]]["score"]) == pytest.approx(float(ref["score"]), abs=1e-9)


def test_submission_errors_are_one_line(tmp_path: Path, capsys):
    assert navsim_main(["submission", str(tmp_path / "missing.json"), "-o", str(tmp_path / "s.pkl")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "missing.json" in err
    assert not (tmp_path / "s.pkl").exists()
