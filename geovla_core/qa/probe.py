"""The objective QA probe (replacing the paper's GPT-Score, appendix C).

Each record's ``truth`` lists the facts its reference answer states. A model's free-text answer is
parsed for the same facts (:mod:`geovla_core.qa.parsing`); a fact is right when the number is within
the fact's stated tolerance or the categorical value is exactly the truth. A sample scores the
fraction of its facts that are right; a category scores the mean over its samples on 0-100; the
static and dynamic scores are the means over their categories (as the paper's table reports).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

from ..errors import DatasetError
from .categories import kind_of
from .facts import FACTS
from .records import QARecord, iter_jsonl

__all__ = ["ProbeResult", "SampleScore", "score_answer", "probe", "read_answers"]


@dataclass(frozen=True)
class SampleScore:
    id: str
    category: str
    score: float  # 0..1
    facts: dict[str, tuple[Any, Any, bool]]  # fact -> (truth, predicted, right)


@dataclass
class ProbeResult:
    """Per-category accuracy (0-100), static / dynamic averages, and the per-sample detail."""

    per_category: dict[str, float]
    counts: dict[str, int]
    static: float | None
    dynamic: float | None
    overall: float
    missing_answers: int
    samples: list[SampleScore] = field(default_factory=list, repr=False)

    def to_dict(self) -> dict[str, Any]:
        return {
            "per_category": {k: round(v, 2) for k, v in self.per_category.items()},
            "counts": dict(self.counts),
            "static": None if self.static is None else round(self.static, 2),
            "dynamic": None if self.dynamic is None else round(self.dynamic, 2),
            "overall": round(self.overall, 2),
            "missing_answers": self.missing_answers,
        }


def score_answer(answer: str | None, truth: Mapping[str, Any], where: str = "record") -> tuple[float, dict]:
    """Score one free-text answer against a truth dict: ``(fraction right, per-fact detail)``."""
    if not truth:
        raise DatasetError(f"{where}: no 'truth' facts to score against (was it built by geovla qa build?)")
    detail: dict[str, tuple[Any, Any, bool]] = {}
    for name, value in truth.items():
        spec = FACTS.get(name)
        if spec is None:
            raise DatasetError(f"{where}: truth fact {name!r} is unknown to the probe; known: {', '.join(sorted(FACTS))}")
        predicted = spec.extract(answer) if answer else None
        detail[name] = (value, predicted, spec.matches(predicted, value))
    right = sum(1 for _, _, ok in detail.values() if ok)
    return right / len(detail), detail


def probe(records: Iterable[QARecord], answers: Mapping[str, str]) -> ProbeResult:
    """Score ``answers`` (record id -> free text) against the records' truth. A record without an answer
    scores 0 and is counted in ``missing_answers``; answers for unknown ids are an error (a mismatched
    answer file should not look like a bad model)."""
    records = list(records)
    ids = {r.id for r in records}
    unknown = [a for a in answers if a not in ids]
    if unknown:
        raise DatasetError(f"{len(unknown)} answer(s) for ids not in the dataset, e.g. {', '.join(unknown[:3])}")
    samples: list[SampleScore] = []
    missing = 0
    for rec in records:
        text = answers.get(rec.id)
        missing += text is None
        s, detail = score_answer(text, rec.truth, where=f"record {rec.id}")
        samples.append(SampleScore(rec.id, rec.category, s, detail))
    by_cat: dict[str, list[float]] = {}
    for s in samples:
        by_cat.setdefault(s.category, []).append(s.score)
    per_cat = {c: 100.0 * sum(v) / len(v) for c, v in sorted(by_cat.items())}
    statics = [v for c, v in per_cat.items() if kind_of(c) == "static"]
    dynamics = [v for c, v in per_cat.items() if kind_of(c) == "dynamic"]
    return ProbeResult(
        per_category=per_cat,
        counts={c: len(v) for c, v in sorted(by_cat.items())},
        static=sum(statics) / len(statics) if statics else None,
        dynamic=sum(dynamics) / len(dynamics) if dynamics else None,
        overall=sum(per_cat.values()) / len(per_cat) if per_cat else 0.0,
        missing_answers=missing,
        samples=samples,
    )


def read_answers(path: str | Path) -> dict[str, str]:
    """Model answers from a file: JSONL lines ``{"id": ..., "answer": ...}`` (or Geo-QA records, whose
    ``gpt`` turn is taken as the answer), or one JSON object mapping id -> answer."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such answers file")
    try:
        whole = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError:
        whole = None  # several lines: JSONL
    if isinstance(whole, dict) and "id" not in whole:
        bad = [k for k, v in whole.items() if not isinstance(v, str)]
        if bad:
            raise DatasetError(f"{path}: answer for id {bad[0]!r} must be a string")
        return dict(whole)
    out: dict[str, str] = {}
    for lineno, obj in iter_jsonl(path):
        where = f"{path}:{lineno}"
        if not isinstance(obj, dict) or not isinstance(obj.get("id"), str):
            raise DatasetError(f"{where}: expected an object with a string 'id'")
        if "answer" in obj:
            answer = obj["answer"]
        elif isinstance(obj.get("conversations"), list) and len(obj["conversations"]) == 2:
            answer = obj["conversations"][1].get("value") if isinstance(obj["conversations"][1], dict) else None
        else:
            raise DatasetError(f"{where}: expected an 'answer' field (or Geo-QA 'conversations')")
        if not isinstance(answer, str):
            raise DatasetError(f"{where}: 'answer' must be a string")
        if obj["id"] in out:
            raise DatasetError(f"{where}: duplicate answer for id {obj['id']!r}")
        out[obj["id"]] = answer
    return out
