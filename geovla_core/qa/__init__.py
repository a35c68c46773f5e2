"""Geo-QA: map-grounded question answering about a driving scene (paper section 3.3, appendices A-C).

* :mod:`records` — the paper's JSONL format, written and read back with validation;
* :mod:`dataset` — a torch ``Dataset`` yielding image, question, answer, text T (= A) and category;
* :mod:`generators` — the built-in generators of the five static and the dynamic categories, registered
  through the ``geovla_register_qa_generators`` hook by :mod:`plugin`;
* :mod:`sampling` / :mod:`build` — category-balanced sampling and building a dataset from scenes;
* :mod:`probe` — the objective probe scoring free-text answers against the stored map truth.
"""

from __future__ import annotations

from typing import Any

from .categories import DYNAMIC_CATEGORIES, STATIC_CATEGORIES, kind_of
from .probe import ProbeResult, probe, read_answers, score_answer
from .records import IMAGE_DIR, RECORDS_FILE, QAPair, QARecord, read_records, write_records
from .scene import AgentState, QAScene

__all__ = [
    "AgentState", "DYNAMIC_CATEGORIES", "GeoQADataset", "IMAGE_DIR", "ProbeResult", "QAPair", "QARecord",
    "QAScene", "RECORDS_FILE", "STATIC_CATEGORIES", "kind_of", "probe", "read_answers", "read_records",
    "score_answer", "write_records",
]


def __getattr__(name: str) -> Any:
    # the torch Dataset is imported on first use, so registering the generators does not load torch
    if name == "GeoQADataset":
        from .dataset import GeoQADataset

        return GeoQADataset
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
