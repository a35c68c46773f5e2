"""OpenScene-format logs and CAM_F0 blobs written here, plus the nuPlan test map (written by GDAL), end to
end: scenes -> Geo-QA (static and dynamic) -> stage 1 -> stage 2 -> geovla plan -> geovla evaluate."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

import openscene_writer
from geovla_core.cli.main import main
from geovla_core.qa.categories import DYNAMIC_CATEGORIES, STATIC_CATEGORIES

CONFIGS = Path(__import__("geovla_core").__file__).resolve().parent / "configs"


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """NAVSIM data written here -> `geovla scenes build --source navsim` -> `geovla qa build` (both kinds)."""
    tmp_path = tmp_path_factory.mktemp("e2e")
    data = openscene_writer.write_dataset(tmp_path / "navsim", n_logs=3, n_frames=28)
    scenes, qa, dyn = tmp_path / "scenes", tmp_path / "qa", tmp_path / "qa_dyn"
    assert main(["scenes", "build", "--source", "navsim", "--data", str(data), "--split", "mini",
                 "--out", str(scenes)]) == 0
    manifest = json.loads((scenes / "manifest.json").read_text())
    tokens = [r["token"] for r in manifest["records"]]
    assert tokens == [f"{c}0000000000000{f}" for c in "abc" for f in ("03", "11")]
    assert manifest["source"] == "navsim" and manifest["split"] == "mini"

    assert main(["qa", "build", "--scenes", str(scenes), "--out", str(qa), "--n", "40"]) == 0
    assert main(["qa", "build", "--scenes", str(scenes), "--out", str(dyn), "--n", "20", "--kind", "dynamic"]) == 0
    return data, scenes, qa, dyn, tokens


def test_geo_qa_from_navsim_scenes(built) -> None:
    """The paper's JSONL: all five static categories from the nuPlan map, the dynamic variant from `anns`,
    `image` = the scene's real CAM_F0 frame as map_qa_images/<token>.jpg, byte for byte."""
    data, scenes, qa, dyn, tokens = built
    for folder, cats, n in ((qa, STATIC_CATEGORIES, 8), (dyn, DYNAMIC_CATEGORIES, 4)):
        records = [json.loads(line) for line in (folder / "geo_qa.jsonl").read_text().splitlines()]
        counts = {c: sum(r["category"] == c for r in records) for c in cats}
        assert counts == {c: n for c in cats}  # all five categories, balanced
        for r in records:
            token = r["scene"]
            assert r["image"] == f"map_qa_images/{token}.jpg"
            (blob,) = (data / "sensor_blobs" / "mini").rglob(f"CAM_F0/{token}.jpg")
            assert (folder / r["image"]).read_bytes() == blob.read_bytes()  # the real front frame, byte for byte
    lead = [json.loads(x) for x in (dyn / "geo_qa.jsonl").read_text().splitlines()]
    assert any(r["category"] == "dyn_lead" and "vehicle" in r["conversations"][1]["value"] for r in lead)


@pytest.mark.slow
def test_navsim_logs_to_evaluate(built, tmp_path, capsys) -> None:
    """... -> stage 1 on that Geo-QA -> stage 2 on the scenes -> geovla plan -> geovla evaluate (tiny sizes)."""
    data, scenes, qa, dyn, tokens = built
    capsys.readouterr()
    s1 = tmp_path / "s1"
    assert main(["pretrain", str(CONFIGS / "pretrain_tiny.yaml"), f"data.path={qa}", "max_steps=2", "epochs=1",
                 "data.batch_size=8", "data.eval_size=8", "-o", str(s1)]) == 0
    assert (s1 / "merged" / "geovla_backbone.json").is_file()

    ft = tmp_path / "ft.yaml"
    ft.write_text(
        "planner:\n  name: recogdrive\n  config:\n    backbone: llava\n"
        f"    backbone_config: {{pretrained: {s1 / 'merged'}}}\n    d_model: 32\n    num_layers: 2\n    num_heads: 4\n"
        f"data: {{scenes: {scenes}, split: train}}\n"
        "finetune: {seed: 0, epochs: 1, batch_size: 4, device: cpu, progress: false}\n")
    capsys.readouterr()
    assert main(["finetune", str(ft), f"output_dir={tmp_path / 's2'}"]) == 0
    out = capsys.readouterr().out
    stage2 = json.loads(out[out.index("{"):])
    assert stage2["scenes"] == 6

    preds = tmp_path / "navtest.jsonl"
    assert main(["plan", "--planner", stage2["planner_dir"], "--scene", str(scenes), "--all", "-o", str(preds)]) == 0
    per_scene = tmp_path / "scores.csv"
    rc = main(["evaluate", "--scenes", str(scenes), "--predictions", str(preds), "--csv", str(per_scene)])
    assert rc == 0
    rows = list(csv.DictReader(per_scene.open()))
    assert sorted(r["token"] for r in rows) == sorted(tokens) and all(r["valid"] == "1" for r in rows)
    for r in rows:
        assert 0.0 <= float(r["score"]) <= 1.0
