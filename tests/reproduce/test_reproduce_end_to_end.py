"""``geovla reproduce all`` end to end at a tiny size: every table on both held-out sets, differences with
intervals, Markdown + JSON + figures in one folder, and a resumed run redoes nothing already finished."""

from __future__ import annotations

import json

import pytest

pytestmark = pytest.mark.requires_plugins("hf", "dynvla")  # the quickstart's backbone and planners

from geovla_core.cli.main import main
from geovla_core.testing import torch_threads

TINY = ["seeds=[0,1]", "scenes.n=150", "scenes.workers=1", "eval.same_map_scenes=6", "eval.held_out_map_scenes=6",
        "eval.figures=2", "eval.bootstrap_draws=100", "qa.n=40", "qa.probe_n=10", "qa.probe_max_new_tokens=4",
        "pretrain.epochs=1", "pretrain.data.eval_size=8", "pretrain.data.batch_size=8", "finetune.epochs=1",
        "backbone.tokenizer_corpus=20", "backbone.tiny.llm_hidden=32", "backbone.tiny.vision_hidden=32",
        "planners.dynvla.d_model=32", "planners.dynvla.num_layers=1",
        "tables.table1.planners=[dynvla]", "tables.table2.planners=[dynvla]", "tables.table3.planners=[dynvla]"]


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    with torch_threads(1):
        assert main(["reproduce", "all", *TINY, f"output_dir={out}"]) == 0
    return out


def test_every_table_on_both_sets_with_paired_intervals(reproduced):
    res = json.loads((reproduced / "results.json").read_text())
    assert set(res["tables"]) == {"table1", "table2", "table3", "probe"}
    for table, rows_expected in (("table1", 2), ("table2", 4), ("table3", 3)):
        sets = res["tables"][table]["sets"]
        assert set(sets) == {"same_map", "held_out_maps"}
        for rows in sets.values():
            assert len(rows) == rows_expected
            for r in rows:
                assert all(r[k] is not None for k in ("nc", "dac", "ttc", "comfort", "ep", "score", "l2"))
                assert r["seeds"] == 2
            for r in rows[1:]:
                d = r["pdms_minus_baseline"]
                assert d["ci95"][0] <= d["mean"] <= d["ci95"][1] and d["seeds"] == 2 and d["scenes"] == 6
    for rows in res["tables"]["table3"]["sets"].values():
        d = rows[2]["pdms_minus_dynamic"]  # Static minus Dynamic, paired over scenes and seeds
        assert rows[2]["row"] == "Static" and d["ci95"][0] <= d["mean"] <= d["ci95"][1]
    assert "Static - Dynamic [95% CI]" in (reproduced / "tables.md").read_text()
    t2 = res["tables"]["table2"]["sets"]["held_out_maps"]
    assert [r["row"] for r in t2] == ["Baseline", "HD map encoder", "Lane detection", "Geo-QA (Geo-VLA)"]
    assert all(r["inference_ratio"] > 0 for r in t2[1:])
    probe = {r["backbone"]: r for r in res["tables"]["probe"]["rows"]}
    assert set(probe) == {"baseline", "dynamic", "static"}
    assert all(0 <= probe[b][k] <= 100 for b in probe for k in ("static", "dynamic"))
    md = (reproduced / "tables.md").read_text()
    assert "Table 2" in md and "Table 3" in md and "QA probe" in md and "PDMS - baseline [95% CI]" in md
    figures = {p.name for p in (reproduced / "figures").glob("*.png")}
    assert {"table1_differences.png", "qualitative_dynvla.png"} <= figures
    assert not list(reproduced.rglob(".*.tmp*")), "a temporary file was left behind"


def test_the_table_is_computed_from_the_stored_per_scene_scores(reproduced):
    res = json.loads((reproduced / "results.json").read_text())
    base = [json.loads((reproduced / "runs" / f"dynvla-baseline-none-s{s}.json").read_text()) for s in (0, 1)]
    geo = [json.loads((reproduced / "runs" / f"dynvla-static-none-s{s}.json").read_text()) for s in (0, 1)]
    for set_name in ("same_map", "held_out_maps"):
        diffs = [(g["sets"][set_name]["scores"][t] or 0.0) - (b["sets"][set_name]["scores"][t] or 0.0)
                 for b, g in zip(base, geo) for t in b["sets"][set_name]["scores"]]
        row = res["tables"]["table1"]["sets"][set_name][1]
        assert row["pdms_minus_baseline"]["mean"] == pytest.approx(sum(diffs) / len(diffs))


def test_a_rerun_resumes_and_redoes_only_what_is_missing(reproduced, monkeypatch, request):
    # the rerun (table3 only) rewrites results.json, tables.md and figures/, which the module's other tests read:
    # put them back afterwards, or those tests fail when they run after this one (random order)
    kept = {p: p.read_bytes() for p in [reproduced / "results.json", reproduced / "tables.md",
                                        *(reproduced / "figures").iterdir()]}
    request.addfinalizer(lambda: [p.write_bytes(data) for p, data in kept.items()])
    runs = reproduced / "runs"
    before = {p.name: p.stat().st_mtime_ns for p in runs.glob("*.json")}
    (runs / "dynvla-dynamic-none-s1.json").unlink()  # as if killed before this run finished
    import geovla_core.recipe.stage1 as stage1

    monkeypatch.setattr(stage1, "pretrain", lambda *a, **k: pytest.fail("a finished stage 1 was redone"))
    with torch_threads(1):
        assert main(["reproduce", "table3", *TINY, f"output_dir={reproduced}"]) == 0
    after = {p.name: p.stat().st_mtime_ns for p in runs.glob("*.json")}
    assert "dynvla-dynamic-none-s1.json" in after
    changed = {k for k in before if after[k] != before[k]} - {"dynvla-dynamic-none-s1.json"}
    assert changed == set(), f"finished runs were redone: {changed}"
