"""Line-numbered JSON Lines errors of the scene and prediction loaders (shared geovla_core.scoring.jsonl)."""

from __future__ import annotations

import gzip

import pytest

from geovla_core.scoring.errors import PredictionError, SceneFormatError
from geovla_core.scoring.io import iter_scene_file
from geovla_core.scoring.jsonl import json_lines
from geovla_core.scoring.predictions import load_predictions


def test_json_lines_skips_blanks_and_counts_them():
    rows = list(json_lines(['{"a": 1}', "", "  ", "[2]"], "f.jsonl", PredictionError))
    assert rows == [("f.jsonl:1", {"a": 1}), ("f.jsonl:4", [2])]
    with pytest.raises(PredictionError, match=r"^f.jsonl:2: invalid JSON \(Expecting value\)$"):
        list(json_lines(['{"a": 1}', "oops"], "f.jsonl", PredictionError))


def test_prediction_file_names_the_bad_line(tmp_path):
    f = tmp_path / "p.jsonl"
    f.write_text('{"token": "a", "poses": [[0, 0, 0]]}\n\n{"token": "b", "poses": \n')
    with pytest.raises(PredictionError, match=r"p.jsonl:3: invalid JSON"):
        load_predictions(f)
    f.write_text('{"token": "a", "poses": [[1, 2, 0]]}\n\n{"token": "b", "poses": [[3, 4, 0]], "interval_length": 0.1}\n')
    assert load_predictions(f) == {"a": {"poses": [[1, 2, 0]], "interval_length": 0.5},
                                   "b": {"poses": [[3, 4, 0]], "interval_length": 0.1}}


def test_gzipped_scene_file_names_the_bad_line(tmp_path):
    f = tmp_path / "s.jsonl.gz"
    with gzip.open(f, "wt", encoding="utf-8") as fh:
        fh.write("\n\nnot json\n")
    with pytest.raises(SceneFormatError, match=r"s.jsonl.gz:3: invalid JSON"):
        list(iter_scene_file(f))
