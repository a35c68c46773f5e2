"""The truth features of examples/retrieval_decomposition.py (the oracle side of its table)."""

import importlib.util
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "retrieval_decomposition.py"


def load_example():
    spec = importlib.util.spec_from_file_location("retrieval_decomposition", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_truth_features_standardise_numbers_and_one_hot_the_rest():
    ex = load_example()
    items = [{"id": "a", "category": "boundary"}, {"id": "b", "category": "boundary"},
             {"id": "c", "category": "lane"}]
    records = {"a": {"truth": {"left_m": 1.0}}, "b": {"truth": {"left_m": 3.0}},
               "c": {"truth": {"lanes": "two", "ok": True}}}
    f = ex.truth_features(items, records)
    # columns: 2 categories, 1 numeric (boundary, left_m), one-hot (lane, lanes, "two") and (lane, ok, true)
    assert f.shape == (3, 5)
    assert f[:, :2].tolist() == [[1, 0], [1, 0], [0, 1]]
    assert f[0, 2] == pytest.approx(-1.0, abs=1e-5) and f[1, 2] == pytest.approx(1.0, abs=1e-5)
    assert f[2, 2] == 0 and f[2, 3:].tolist() == [1, 1] and f[:2, 3:].abs().sum() == 0
