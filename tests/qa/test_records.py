"""The Geo-QA JSONL format: round trip, validation naming the line, image paths, the torch Dataset."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from PIL import Image

from geovla_core.errors import DatasetError
from geovla_core.qa.dataset import GeoQADataset
from geovla_core.qa.records import QAPair, QARecord, read_records, write_records


def _record(i: int = 1910, category: str = "boundary", image: str = "map_qa_images/tok.jpg") -> QARecord:
    return QARecord(
        id=f"mapqa_{i:06d}", image=image, category=category,
        question="Approximately how far is the ego vehicle from the left and right road boundaries?",
        answer="The ego vehicle is about 2.9 m from the left road boundary and about 2.5 m from the right road boundary.",
        truth={"left_boundary_m": 2.93, "right_boundary_m": 2.51}, extra={"scene": "tok"},
    )


def _dataset(tmp_path, records):
    (tmp_path / "map_qa_images").mkdir(exist_ok=True)
    Image.fromarray(np.full((6, 8, 3), 100, np.uint8)).save(tmp_path / "map_qa_images" / "tok.jpg")
    write_records(tmp_path / "geo_qa.jsonl", records)
    return tmp_path


def test_paper_record_round_trip(tmp_path):
    root = _dataset(tmp_path, [_record()])
    line = json.loads((root / "geo_qa.jsonl").read_text().splitlines()[0])
    assert line["id"] == "mapqa_001910" and line["image"] == "map_qa_images/tok.jpg" and line["category"] == "boundary"
    assert line["conversations"][0] == {"from": "human", "value": "<image>\n" + _record().question}
    assert line["conversations"][1] == {"from": "gpt", "value": _record().answer}
    (rec,) = read_records(root)
    assert rec == _record()


def _write_raw(tmp_path, lines):
    _dataset(tmp_path, [])
    (tmp_path / "geo_qa.jsonl").write_text("\n".join(lines) + "\n")
    return tmp_path


def _good() -> dict:
    return _record().to_json()


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda r: r.pop("image"), "missing field(s) image"),
        (lambda r: r.update(id="sample-1"), "field 'id'"),
        (lambda r: r.update(category="weather"), "unknown category 'weather'"),
        (lambda r: r.update(image="../outside.jpg"), "escapes the dataset root"),
        (lambda r: r.update(image="/etc/passwd"), "escapes the dataset root"),
        (lambda r: r["conversations"][0].update(value="no image token"), "must start with '<image>"),
        (lambda r: r["conversations"][1].update({"from": "human"}), "conversations[1].from must be 'gpt'"),
        (lambda r: r["conversations"].pop(), "two turns"),
        (lambda r: r.update(truth={"left_boundary_m": [1, 2]}), "truth fact 'left_boundary_m'"),
    ],
)
def test_reader_names_line_and_field(tmp_path, mutate, message):
    bad = _good()
    mutate(bad)
    second = dict(_good(), id="mapqa_000002")
    root = _write_raw(tmp_path, [json.dumps(second), json.dumps(bad)])
    with pytest.raises(DatasetError, match=r"geo_qa\.jsonl:2: .*" + re.escape(message)):
        read_records(root)


def test_reader_rejects_bad_json_and_duplicates(tmp_path):
    root = _write_raw(tmp_path, [json.dumps(_good()), "{not json"])
    with pytest.raises(DatasetError, match=r"geo_qa\.jsonl:2: invalid JSON"):
        read_records(root)
    root = _write_raw(tmp_path, [json.dumps(_good()), "", json.dumps(_good())])
    with pytest.raises(DatasetError, match=r"geo_qa\.jsonl:3: duplicate id 'mapqa_001910' \(first on line 1\)"):
        read_records(root)


def test_reader_reports_missing_images(tmp_path):
    recs = [_record(1), _record(2, image="map_qa_images/gone.jpg")]
    root = _dataset(tmp_path, recs)
    with pytest.raises(DatasetError, match=r"1 image\(s\) missing .*line 2: map_qa_images/gone\.jpg"):
        read_records(root)
    assert len(read_records(root, check_images=False)) == 2


def test_symlink_escaping_root_is_rejected(tmp_path):
    outside = tmp_path / "outside.jpg"
    Image.fromarray(np.zeros((2, 2, 3), np.uint8)).save(outside)
    root = tmp_path / "ds"
    root.mkdir()
    _dataset(root, [_record(image="map_qa_images/link.jpg")])
    (root / "map_qa_images" / "link.jpg").symlink_to(outside)
    with pytest.raises(DatasetError, match="resolves outside the dataset root"):
        read_records(root)


def test_torch_dataset_items(tmp_path):
    root = _dataset(tmp_path, [_record(1), _record(2, category="lane")])
    ds = GeoQADataset(root)
    assert len(ds) == 2 and ds.categories == ["boundary", "lane"]
    item = ds[1]
    assert item["image"].shape == (6, 8, 3) and item["image"].dtype == np.uint8
    assert item["text"] == item["answer"] == _record().answer
    assert item["question"].startswith("Approximately") and item["category"] == "lane"
    assert len(GeoQADataset(root, categories=["lane"])) == 1
    with pytest.raises(IndexError):
        ds[2]


def test_qapair_validates():
    with pytest.raises(DatasetError, match="QAPair.answer"):
        QAPair("q?", "  ")
    with pytest.raises(DatasetError, match="not finite"):
        QAPair("q?", "a", {"x": float("nan")})


def test_category_added_by_a_plugin_is_accepted(tmp_path):
    from geovla_core import hookimpl
    from geovla_core.plugins import register_plugin, unregister_plugin
    from geovla_core.qa.records import QAPair as Pair

    class Weather:
        category, kind = "weather", "static"

        def generate(self, scene, rng):
            return Pair("Is it raining?", "No, the road is dry.", {})

    class Plugin:
        @hookimpl
        def geovla_register_qa_generators(self, register):
            register("weather", Weather())

    root = _dataset(tmp_path, [_record(category="weather")])
    with pytest.raises(DatasetError, match="unknown category 'weather'"):
        read_records(root)
    name = register_plugin(Plugin(), "weather-plugin")
    try:
        assert read_records(root)[0].category == "weather"
    finally:
        unregister_plugin(name)
