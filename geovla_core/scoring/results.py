"""Per-scene and benchmark results of the PDM score, with the paper-style summary and the CSV."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

METRICS = ("nc", "dac", "ddc", "ttc", "comfort", "ep", "score")
# column headers of the paper's Table 1 (PDMS is the mean of per-scene scores)
TABLE_COLUMNS = (("NC", "nc"), ("DAC", "dac"), ("TTC", "ttc"), ("C", "comfort"), ("EP", "ep"), ("PDMS", "score"))


@dataclass
class SceneScore:
    """One scene: the agent's sub-scores and PDMS, or ``valid=False`` with the reason."""

    token: str
    valid: bool
    reason: str | None = None
    nc: float = math.nan
    dac: float = math.nan
    ddc: float = math.nan
    ttc: float = math.nan
    comfort: float = math.nan
    ep: float = math.nan
    score: float = math.nan
    details: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def invalid(cls, token: str, reason: str) -> SceneScore:
        return cls(token=token, valid=False, reason=reason)

    def row(self) -> dict[str, Any]:
        out: dict[str, Any] = {"token": self.token, "valid": int(self.valid)}
        for m in METRICS:
            out[m] = "" if not self.valid else repr(float(getattr(self, m)))
        out["progress_raw"] = self.details.get("progress_raw", "")
        out["reference_progress_raw"] = self.details.get("reference_progress_raw", "")
        out["reason"] = self.reason or ""
        return out


@dataclass
class PDMSResult:
    scenes: list[SceneScore]

    @property
    def valid(self) -> list[SceneScore]:
        return [s for s in self.scenes if s.valid]

    @property
    def invalid(self) -> list[SceneScore]:
        return [s for s in self.scenes if not s.valid]

    def summary(self) -> dict[str, Any]:
        """Means over the valid scenes (PDMS = mean of per-scene PDMS, not the formula on the means), as
        NAVSIM v1.1 reports them, and ``score_all_scenes``: PDMS over every scene with each missing or
        invalid scene scored 0 (the number a missing scene cannot improve)."""
        valid = self.valid
        out: dict[str, Any] = {"n_scenes": len(self.scenes), "n_valid": len(valid), "n_invalid": len(self.invalid)}
        for m in METRICS:
            out[m] = sum(getattr(s, m) for s in valid) / len(valid) if valid else math.nan
        out["score_all_scenes"] = sum(s.score for s in valid) / len(self.scenes) if self.scenes else math.nan
        out["invalid"] = [(s.token, s.reason) for s in self.invalid]
        return out

    @property
    def pdms(self) -> float:
        return self.summary()["score"]

    def by_token(self) -> dict[str, SceneScore]:
        return {s.token: s for s in self.scenes}

    def table(self) -> str:
        """The summary in the paper's Table 1 layout (see :func:`format_table`)."""
        return format_table(self.summary())

    def to_csv(self, path: str | Path) -> None:
        rows = [s.row() for s in self.scenes]
        fields = ["token", "valid", *METRICS, "progress_raw", "reference_progress_raw", "reason"]
        from ..atomic import atomic_file

        with atomic_file(path, "w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=fields)
            w.writeheader()
            w.writerows(rows)


def format_table(summary: dict[str, Any]) -> str:
    """As the paper's Table 1: NC, DAC, TTC, C, EP in percent with two decimals, PDMS in percent with one
    (e.g. ``98.50  98.20  95.30  100.00  89.00  92.1``), then the scene counts and every invalid scene."""
    head = "  ".join(f"{name:>6}" for name, _ in TABLE_COLUMNS)
    vals = "  ".join(f"{100.0 * summary[key]:6.{1 if key == 'score' else 2}f}" for _, key in TABLE_COLUMNS)
    lines = [head, vals,
             f"scenes: {summary['n_scenes']}  valid: {summary['n_valid']}  invalid: {summary['n_invalid']}"]
    if summary["n_invalid"] and "score_all_scenes" in summary:
        lines.append(f"PDMS over the {summary['n_valid']} valid scenes (NAVSIM's report): {100.0 * summary['score']:.1f}; "
                     f"over all {summary['n_scenes']} scenes with the {summary['n_invalid']} invalid ones scored 0: "
                     f"{100.0 * summary['score_all_scenes']:.1f}")
    for token, reason in summary["invalid"]:
        lines.append(f"  invalid {token}: {reason}")
    return "\n".join(lines)
