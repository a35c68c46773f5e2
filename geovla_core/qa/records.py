"""The Geo-QA JSONL format (paper appendix B): one record a line, written and read back with validation.

A record::

    {"id": "mapqa_001910", "image": "map_qa_images/<token>.jpg", "category": "boundary",
     "conversations": [{"from": "human", "value": "<image>\\n<question>"},
                       {"from": "gpt", "value": "<answer>"}],
     "truth": {"left_boundary_m": 2.93, "right_boundary_m": 2.51}, "scene": "<token>"}

``id``, ``image``, ``category`` and ``conversations`` are the paper's fields, unchanged. ``truth`` (the
structured facts the answer states, scored by :mod:`geovla_core.qa.probe`) and ``scene`` are extra
fields; readers that only know the paper's format ignore them.
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from collections.abc import Iterable, Iterator, Mapping
from typing import Any

from ..errors import DatasetError
from .categories import DYNAMIC_CATEGORIES, STATIC_CATEGORIES

__all__ = [
    "IMAGE_DIR",
    "iter_jsonl",
    "RECORDS_FILE",
    "QAPair",
    "QARecord",
    "read_records",
    "write_records",
    "resolve_records_path",
]

IMAGE_DIR = "map_qa_images"
RECORDS_FILE = "geo_qa.jsonl"
IMAGE_TOKEN = "<image>"
_ID_RE = re.compile(r"^[a-z][a-z0-9]*_\d{6,}$")
_CATEGORY_RE = re.compile(r"^[a-z][a-z0-9_]*$")
_FIELDS = ("id", "image", "category", "conversations")


def _fact_problem(name: str, value: Any) -> str | None:
    """A known fact's value of the wrong type or label (the probe could not compare it); unknown fact
    names are left to the probe, which names them."""
    from .facts import FACTS

    spec = FACTS.get(name)
    return spec.truth_problem(value) if spec is not None else None


def _check_truth(truth: Any, where: str) -> dict[str, Any]:
    if not isinstance(truth, Mapping):
        raise DatasetError(f"{where}: field 'truth' must be an object of fact name -> value, got {type(truth).__name__}")
    out: dict[str, Any] = {}
    for key, value in truth.items():
        if not isinstance(key, str) or not key:
            raise DatasetError(f"{where}: field 'truth' has a non-string fact name {key!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise DatasetError(f"{where}: truth fact '{key}' is not finite ({value})")
        if not isinstance(value, (bool, int, float, str)):
            raise DatasetError(f"{where}: truth fact '{key}' must be a number, string or boolean, got {type(value).__name__}")
        problem = _fact_problem(key, value)
        if problem:
            raise DatasetError(f"{where}: truth fact '{key}' {problem}")
        out[key] = value
    return out


@dataclass(frozen=True)
class QAPair:
    """What a generator returns: a question, a plain-language answer and the facts the answer states.

    ``truth`` maps fact names known to the probe (:data:`geovla_core.qa.probe.FACTS`) to their map
    values, unrounded; the probe parses the same facts out of a model's free-text answer.
    """

    question: str
    answer: str
    truth: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("question", "answer"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value.strip():
                raise DatasetError(f"QAPair.{name} must be a non-empty string, got {value!r}")
        object.__setattr__(self, "truth", _check_truth(self.truth, "QAPair"))


@dataclass(frozen=True)
class QARecord:
    """One Geo-QA sample as stored on disk."""

    id: str
    image: str
    category: str
    question: str
    answer: str
    truth: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def text(self) -> str:
        """The contrastive text T of the sample; the paper sets T = A."""
        return self.answer

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "id": self.id,
            "image": self.image,
            "category": self.category,
            "conversations": [
                {"from": "human", "value": f"{IMAGE_TOKEN}\n{self.question}"},
                {"from": "gpt", "value": self.answer},
            ],
        }
        if self.truth:
            out["truth"] = dict(self.truth)
        out.update(self.extra)
        return out

    @classmethod
    def from_json(cls, obj: Any, where: str, categories: Iterable[str] | None = None) -> "QARecord":
        """Validate one decoded line; ``where`` (``file:line``) starts every error message."""
        if not isinstance(obj, dict):
            raise DatasetError(f"{where}: a record must be a JSON object, got {type(obj).__name__}")
        missing = [f for f in _FIELDS if f not in obj]
        if missing:
            raise DatasetError(f"{where}: missing field(s) {', '.join(missing)}")
        rid, image, category, conv = obj["id"], obj["image"], obj["category"], obj["conversations"]
        if not isinstance(rid, str) or not _ID_RE.match(rid):
            raise DatasetError(f"{where}: field 'id' must look like 'mapqa_001910', got {rid!r}")
        if not isinstance(category, str) or not _CATEGORY_RE.match(category):
            raise DatasetError(f"{where}: field 'category' must be a lower-case name, got {category!r}")
        allowed = set(categories) if categories is not None else set(STATIC_CATEGORIES + DYNAMIC_CATEGORIES)
        if category not in allowed and categories is None:
            allowed |= registered_categories()
        if category not in allowed:
            raise DatasetError(f"{where}: unknown category {category!r}; known: {', '.join(sorted(allowed))}")
        _check_image_path(image, where)
        question, answer = _check_conversations(conv, where)
        truth = _check_truth(obj["truth"], where) if "truth" in obj else {}
        extra = {k: v for k, v in obj.items() if k not in _FIELDS and k != "truth"}
        return cls(rid, image, category, question, answer, truth, extra)


def registered_categories() -> set[str]:
    """Categories of every registered Geo-QA generator (a plugin may add a category of its own)."""
    from ..plugins import get_registry

    return {c for c in (getattr(e.obj, "category", None) for e in get_registry("qa_generator")) if isinstance(c, str)}


def _check_image_path(image: Any, where: str) -> None:
    if not isinstance(image, str) or not image:
        raise DatasetError(f"{where}: field 'image' must be a relative path string, got {image!r}")
    p = PurePosixPath(image.replace("\\", "/"))
    if p.is_absolute() or re.match(r"^[A-Za-z]:", image) or ".." in p.parts:
        raise DatasetError(f"{where}: image path {image!r} escapes the dataset root (absolute or '..')")


def _check_conversations(conv: Any, where: str) -> tuple[str, str]:
    if not isinstance(conv, list) or len(conv) != 2:
        raise DatasetError(f"{where}: field 'conversations' must be a list of two turns (human, gpt)")
    for i, (turn, speaker) in enumerate(zip(conv, ("human", "gpt"))):
        if not isinstance(turn, dict) or set(turn) - {"from", "value"} or "from" not in turn or "value" not in turn:
            raise DatasetError(f"{where}: conversations[{i}] must be an object with 'from' and 'value'")
        if turn["from"] != speaker:
            raise DatasetError(f"{where}: conversations[{i}].from must be {speaker!r}, got {turn['from']!r}")
        if not isinstance(turn["value"], str) or not turn["value"].strip():
            raise DatasetError(f"{where}: conversations[{i}].value must be a non-empty string")
    human = conv[0]["value"]
    if not human.startswith(IMAGE_TOKEN + "\n"):
        raise DatasetError(f"{where}: conversations[0].value must start with '<image>\\n' followed by the question")
    question = human[len(IMAGE_TOKEN) + 1:].strip()
    if not question:
        raise DatasetError(f"{where}: conversations[0].value has no question after '<image>'")
    if IMAGE_TOKEN in question or IMAGE_TOKEN in conv[1]["value"]:
        raise DatasetError(f"{where}: '<image>' may appear only once, at the start of the human turn")
    return question, conv[1]["value"].strip()


def resolve_records_path(path: str | Path) -> tuple[Path, Path]:
    """``(jsonl_file, dataset_root)`` for a dataset directory or a JSONL file inside its root."""
    from ..atomic import check_complete

    p = Path(path)
    check_complete(p if p.is_dir() else p.parent, "Geo-QA dataset")
    if p.is_dir():
        candidate = p / RECORDS_FILE
        if not candidate.is_file():
            jsonls = sorted(p.glob("*.jsonl"))
            if len(jsonls) != 1:
                raise DatasetError(f"{p}: expected {RECORDS_FILE} (or exactly one .jsonl file) in the dataset directory")
            candidate = jsonls[0]
        return candidate, p
    if not p.is_file():
        raise DatasetError(f"{p}: no such Geo-QA dataset (directory or .jsonl file)")
    return p, p.parent


def read_records(
    path: str | Path,
    *,
    check_images: bool = True,
    categories: Iterable[str] | None = None,
) -> list[QARecord]:
    """Read and validate every record of a Geo-QA JSONL file (or a dataset directory).

    Errors name the file and the 1-based line. Duplicate ids are an error. With ``check_images`` every
    referenced image must exist under the dataset root (the directory holding the JSONL file); the
    error lists how many are missing and the first few with their lines. ``categories`` restricts the
    allowed category names (default: the built-in static and dynamic ones).
    """
    file, root = resolve_records_path(path)
    cats = tuple(categories) if categories is not None else None
    records: list[QARecord] = []
    seen: dict[str, int] = {}
    lines: list[int] = []
    for lineno, obj in iter_jsonl(file):
        where = f"{file}:{lineno}"
        rec = QARecord.from_json(obj, where, cats)
        if rec.id in seen:
            raise DatasetError(f"{where}: duplicate id {rec.id!r} (first on line {seen[rec.id]})")
        seen[rec.id] = lineno
        records.append(rec)
        lines.append(lineno)
    if check_images:
        root_resolved = root.resolve()
        missing = []
        for rec, lineno in zip(records, lines):
            target = (root / rec.image).resolve()
            if not target.is_relative_to(root_resolved):  # a symlink pointing out of the root
                raise DatasetError(f"{file}:{lineno}: image {rec.image!r} resolves outside the dataset root {root}")
            if not target.is_file():
                missing.append(f"line {lineno}: {rec.image}")
        if missing:
            shown = "; ".join(missing[:5]) + (f"; ... ({len(missing) - 5} more)" if len(missing) > 5 else "")
            raise DatasetError(f"{file}: {len(missing)} image(s) missing under {root}: {shown}")
    return records


def iter_jsonl(path: Path) -> Iterator[tuple[int, Any]]:
    """``(line_number, decoded_object)`` for each non-empty line; errors name the line."""
    with open(path, "rb") as fh:
        for lineno, raw in enumerate(fh, start=1):
            try:
                line = raw.decode("utf-8")
            except UnicodeDecodeError:
                raise DatasetError(f"{path}:{lineno}: not UTF-8 text (Geo-QA files are UTF-8 JSON Lines)") from None
            if line.strip():
                try:
                    yield lineno, json.loads(line)
                except json.JSONDecodeError as exc:
                    raise DatasetError(f"{path}:{lineno}: invalid JSON ({exc.msg} at column {exc.colno})") from None


def write_records(path: str | Path, records: Iterable[QARecord]) -> int:
    """Write records as JSONL atomically (temporary file then rename); returns the count written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    n = 0
    with open(tmp, "w", encoding="utf-8") as fh:
        for rec in records:
            fh.write(json.dumps(rec.to_json(), ensure_ascii=False) + "\n")
            n += 1
    os.replace(tmp, path)
    return n
