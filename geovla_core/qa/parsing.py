"""Reading facts back out of free-text answers, for the objective probe.

An answer is split into clauses (sentences, then ``;``, ``and``, ``but``, ``while``, ``whereas``), and
each fact (:class:`FactSpec`) looks only at the clauses that mention its cue. Within such a clause:

* ``number`` facts take the number with the fact's unit nearest to the cue (units are converted:
  km/h and mph to m/s, metres spelled out, degrees as ``deg``/``degrees``/``°``);
* ``count`` facts take the cardinal (``3``, ``three``, ``a single``) right before one of the fact's nouns;
* ``ordinal`` facts take an ordinal (``2nd``, ``second``, ``lane 2``) nearest to the cue, with
  ``leftmost``/``rightmost``/``only`` as 1;
* ``choice`` facts take the first label whose pattern matches the clause (negative labels come first,
  so "does not merge" is read as ``no`` before "merge" could be read as ``yes``).

A fact the text does not state is ``None`` and scores as wrong.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

__all__ = ["FactSpec", "split_clauses", "parse_cardinal", "parse_ordinal"]

_WORDS = {
    "zero": 0, "no": 0, "none": 0, "one": 1, "a": 1, "an": 1, "single": 1, "two": 2, "three": 3, "four": 4,
    "five": 5, "six": 6, "seven": 7, "eight": 8, "nine": 9, "ten": 10, "eleven": 11, "twelve": 12,
    "thirteen": 13, "fourteen": 14, "fifteen": 15, "sixteen": 16, "seventeen": 17, "eighteen": 18,
    "nineteen": 19, "twenty": 20,
}
_ORDINALS = {
    "first": 1, "second": 2, "third": 3, "fourth": 4, "fifth": 5, "sixth": 6, "seventh": 7, "eighth": 8,
    "ninth": 9, "tenth": 10,
}
_SPLIT_RE = re.compile(r"(?<!\d)\.(?!\d)|\.(?=\s)|[;!?]|,?\s+(?:and|but|while|whereas)\s+", re.IGNORECASE)
_NUM = r"(?<![\w.])(-?\d+(?:\.\d+)?)"
#: unit name -> (regex after the number, factor to the fact's unit)
_UNITS: dict[str, list[tuple[str, float]]] = {
    "m": [(r"\s*(?:m|metres?|meters?)\b(?!/|\s*per)", 1.0), (r"\s*km\b(?!/)", 1000.0)],
    "m/s": [(r"\s*(?:m/s|metres? per second|meters? per second|mps)", 1.0),
            (r"\s*(?:km/h|kmh|kph|kilometres? per hour|kilometers? per hour)", 1 / 3.6),
            (r"\s*mph\b", 0.44704)],
    "deg": [(r"\s*(?:°|deg\b|degrees?\b)", 1.0)],
    "1/m": [(r"\s*(?:/m|1/m|per (?:metre|meter)|m\^?-1)", 1.0)],
}


def split_clauses(text: str) -> list[str]:
    """Sentences, then clauses joined by ``;``/``and``/``but``/``while``/``whereas``; decimals stay whole."""
    return [c.strip() for c in _SPLIT_RE.split(text) if c and c.strip()]


def parse_cardinal(word: str) -> int | None:
    w = word.lower().strip()
    if w.isdigit():
        return int(w)
    return _WORDS.get(w)


def parse_ordinal(word: str) -> int | None:
    w = word.lower().strip()
    m = re.fullmatch(r"(\d+)(?:st|nd|rd|th)", w)
    if m:
        return int(m.group(1))
    return _ORDINALS.get(w)


@dataclass(frozen=True)
class FactSpec:
    """How to find one fact in an answer and how to compare it with the truth.

    Arguments:
        name: the key in a record's ``truth``.
        kind: ``number``, ``count``, ``ordinal`` or ``choice``.
        cue: regex a clause must match to be read for this fact (``""``: every clause).
        unit: for numbers, one of ``m``, ``m/s``, ``deg``, ``1/m``.
        abs_tol / rel_tol: a number is right when ``|x - truth| <= max(abs_tol, rel_tol * |truth|)``.
        nouns: for counts, regex of the counted thing (``vehicles?|cars?``).
        choices: for choices, ``(label, regex)`` tried in order.
        side: for ordinals, ``left`` or ``right`` (which of ``leftmost``/``rightmost`` means 1).
    """

    name: str
    kind: str
    cue: str = ""
    unit: str = ""
    abs_tol: float = 0.0
    rel_tol: float = 0.0
    nouns: str = ""
    choices: tuple[tuple[str, str], ...] = ()
    side: str = ""
    description: str = ""
    _cue_re: Any = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.kind not in ("number", "count", "ordinal", "choice"):
            raise ValueError(f"fact {self.name}: unknown kind {self.kind!r}")
        if self.kind == "number" and self.unit not in _UNITS:
            raise ValueError(f"fact {self.name}: unit must be one of {', '.join(_UNITS)}")
        if self.kind == "choice" and not self.choices:
            raise ValueError(f"fact {self.name}: a choice fact needs choices")
        object.__setattr__(self, "_cue_re", re.compile(self.cue, re.IGNORECASE) if self.cue else None)

    # -- extraction ------------------------------------------------------------------------------
    def extract(self, text: str) -> Any:
        """The fact's value as stated in ``text``, or None when the text does not state it."""
        for clause in split_clauses(text):
            cue = self._cue_re.search(clause) if self._cue_re is not None else None
            if self._cue_re is not None and cue is None:
                continue
            anchor = cue.start() if cue is not None else 0
            value = getattr(self, f"_extract_{self.kind}")(clause, anchor)
            if value is not None:
                return value
        return None

    def _extract_number(self, clause: str, anchor: int) -> float | None:
        best: tuple[int, float] | None = None
        for unit_re, factor in _UNITS[self.unit]:
            for m in re.finditer(_NUM + unit_re, clause, re.IGNORECASE):
                dist = abs(m.start() - anchor)
                if best is None or dist < best[0]:
                    best = (dist, float(m.group(1)) * factor)
        return None if best is None else best[1]

    def _extract_count(self, clause: str, anchor: int) -> int | None:
        rx = r"\b(\w+)\s+(?:(?:other|more|separate|distinct|moving|parked|stationary|driving|travel|marked|"
        rx += rf"through|lanes?\s+of|agents?,?)\s+)*(?:{self.nouns})\b"
        found = None
        for m in re.finditer(rx, clause, re.IGNORECASE):
            n = parse_cardinal(m.group(1))
            if n is not None:
                if found is None or abs(m.start() - anchor) < found[0]:
                    found = (abs(m.start() - anchor), n)
        if found is None and re.search(rf"\bno\s+(?:\w+\s+)?(?:{self.nouns})\b", clause, re.IGNORECASE):
            return 0
        return None if found is None else found[1]

    def _extract_ordinal(self, clause: str, anchor: int) -> int | None:
        cands: list[tuple[int, int]] = []
        for m in re.finditer(r"\b(\d+(?:st|nd|rd|th)|first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth)\b",
                             clause, re.IGNORECASE):
            cands.append((abs(m.start() - anchor), parse_ordinal(m.group(1)) or 0))
        for m in re.finditer(r"\blane\s+(?:number\s+)?(\d+)\b", clause, re.IGNORECASE):
            cands.append((abs(m.start() - anchor), int(m.group(1))))
        if self.side and re.search(rf"\b{self.side}most\b", clause, re.IGNORECASE):
            cands.append((0, 1))
        if re.search(r"\b(?:only|single|sole)\s+lane\b", clause, re.IGNORECASE):
            cands.append((0, 1))
        cands = [c for c in cands if c[1] > 0]
        return min(cands)[1] if cands else None

    def _extract_choice(self, clause: str, anchor: int) -> str | None:
        for label, rx in self.choices:
            if re.search(rx, clause, re.IGNORECASE):
                return label
        return None

    # -- validation ------------------------------------------------------------------------------
    def truth_problem(self, truth: Any) -> str | None:
        """Why ``truth`` cannot be this fact's value (a wrong type or an unknown label), or None."""
        if self.kind == "number":
            ok = isinstance(truth, (int, float)) and not isinstance(truth, bool)
            return None if ok else f"must be a number, got {truth!r}"
        if self.kind in ("count", "ordinal"):
            whole = isinstance(truth, int) and not isinstance(truth, bool) or \
                isinstance(truth, float) and truth.is_integer()
            if not whole or truth < (1 if self.kind == "ordinal" else 0):
                return f"must be a whole number {'>= 1' if self.kind == 'ordinal' else '>= 0'}, got {truth!r}"
            return None
        if self.kind == "choice":
            labels = [label for label, _ in self.choices]
            if not isinstance(truth, str) or truth not in labels:
                return f"must be one of {', '.join(labels)}, got {truth!r}"
        return None

    # -- comparison ------------------------------------------------------------------------------
    def matches(self, predicted: Any, truth: Any) -> bool:
        """Whether an extracted value agrees with the truth (tolerance for numbers, exact otherwise)."""
        if predicted is None:
            return False
        if self.kind == "number":
            tol = max(self.abs_tol, self.rel_tol * abs(float(truth)))
            return abs(float(predicted) - float(truth)) <= tol + 1e-9
        if self.kind in ("count", "ordinal"):
            return int(predicted) == int(truth)
        return str(predicted) == str(truth)
