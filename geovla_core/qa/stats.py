"""Summary statistics of a Geo-QA dataset (``geovla qa stats DIR``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .records import QARecord

__all__ = ["DatasetStats", "dataset_stats"]


@dataclass(frozen=True)
class DatasetStats:
    records: int
    images: int
    scenes: int
    per_category: dict[str, dict[str, Any]]

    def to_dict(self) -> dict[str, Any]:
        return {"records": self.records, "images": self.images, "scenes": self.scenes,
                "per_category": self.per_category}

    def table(self) -> str:
        head = f"{'category':<14}{'count':>7}{'answer words (mean/min/max)':>30}{'distinct Q':>12}{'distinct A':>12}{'scenes':>8}"
        rows = [head, "-" * len(head)]
        for cat, s in self.per_category.items():
            words = f"{s['answer_words_mean']:.1f} / {s['answer_words_min']} / {s['answer_words_max']}"
            rows.append(f"{cat:<14}{s['count']:>7}{words:>30}{s['distinct_questions']:>12}"
                        f"{s['distinct_answers']:>12}{s['scenes']:>8}")
        rows.append("-" * len(head))
        rows.append(f"{self.records} records, {self.images} images, {self.scenes} scenes")
        return "\n".join(rows)


def _summary(recs: Sequence[QARecord]) -> dict[str, Any]:
    words = np.array([len(r.answer.split()) for r in recs])
    chars = np.array([len(r.answer) for r in recs])
    return {
        "count": len(recs),
        "answer_words_mean": float(words.mean()), "answer_words_min": int(words.min()), "answer_words_max": int(words.max()),
        "answer_chars_mean": float(chars.mean()),
        "distinct_questions": len({r.question for r in recs}),
        "distinct_answers": len({r.answer for r in recs}),
        "scenes": len({r.extra.get("scene", r.image) for r in recs}),
    }


def dataset_stats(records: Sequence[QARecord]) -> DatasetStats:
    """Counts per category, answer length, distinct questions and answers, scenes used."""
    by_cat: dict[str, list[QARecord]] = {}
    for r in records:
        by_cat.setdefault(r.category, []).append(r)
    per = {c: _summary(v) for c, v in sorted(by_cat.items())}
    if records:
        per["all"] = _summary(records)
    return DatasetStats(len(records), len({r.image for r in records}),
                        len({r.extra.get("scene", r.image) for r in records}), per)
