"""The README's "Use it on NAVSIM" workflow end to end, at toy size, on NAVSIM-format data: OpenScene logs,
CAM_F0 blobs and a nuPlan map (navsim-raw-b, copied into geovla-plugin-nuplan's tests) -> scenes -> Geo-QA ->
stage 1 + stage 2 -> plan -> ``geovla evaluate --metric-cache`` on the metric cache NAVSIM's own
``run_metric_caching`` made from the same logs -> a submission pickle that scores the same."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from geovla_adapter_navsim.cli import main as navsim_main
from geovla_adapter_navsim.submission import read_submission
from geovla_core.cli.main import main as geovla_main

ROOT = Path(__file__).resolve().parents[3]
RAW = ROOT / "plugins" / "geovla-plugin-nuplan" / "tests" / "data" / "navsim-raw-b"
CACHE = Path(__file__).resolve().parent / "data" / "real-caches" / "navsim-raw-b" / "metric_cache"


@pytest.mark.slow
def test_navsim_workflow_from_logs_to_submission(tmp_path: Path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    tokens = sorted(p.parent.name for p in CACHE.glob("*/*/*/metric_cache.pkl"))
    Path("tokens.txt").write_text("\n".join(tokens) + "\n")
    assert geovla_main(["scenes", "build", "--source", "navsim", "--data", str(RAW), "--maps", str(RAW / "maps"),
                        "--split", "synthetic", "--tokens", "tokens.txt", "--out", "scenes"]) == 0
    assert geovla_main(["qa", "build", "--scenes", "scenes", "--out", "geoqa", "--n", "50", "--kind", "static"]) == 0
    capsys.readouterr()
    assert geovla_main(["finetune", str(ROOT / "geovla_core" / "configs" / "finetune_tiny.yaml"), "geo=true",
                        "data.qa=geoqa", "data.scenes=scenes", "planner.name=dynvla", "finetune.epochs=1",
                        "pretrain.max_steps=2", "finetune.progress=false", "output_dir=run"]) == 0
    planner = json.loads(capsys.readouterr().out)["planner_dir"]
    assert geovla_main(["plan", "--planner", planner, "--scene", "scenes", "--all", "-o", "navtest.jsonl"]) == 0
    assert geovla_main(["evaluate", "--metric-cache", str(CACHE), "--predictions", "navtest.jsonl",
                        "--csv", "scores.csv"]) == 0
    rows = list(csv.DictReader(open("scores.csv")))
    assert sorted(r["token"] for r in rows) == tokens and all(r["valid"] == "1" for r in rows)
    assert navsim_main(["submission", "navtest.jsonl", "-o", "submission.pkl", "--team-name", "t"]) == 0
    assert sorted(read_submission("submission.pkl")) == tokens
    assert geovla_main(["evaluate", "--metric-cache", str(CACHE), "--predictions", "submission.pkl",
                        "--csv", "scores_pkl.csv"]) == 0
    again = {r["token"]: r["score"] for r in csv.DictReader(open("scores_pkl.csv"))}
    assert all(float(again[r["token"]]) == pytest.approx(float(r["score"]), abs=1e-6) for r in rows)
