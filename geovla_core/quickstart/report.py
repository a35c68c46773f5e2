"""The results table in the layout of the paper's Table 1 (plus open-loop L2 and the scene counts)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

COLUMNS = (("NC", "nc"), ("DAC", "dac"), ("TTC", "ttc"), ("C", "comfort"), ("EP", "ep"), ("PDMS", "score"))


@dataclass
class Row:
    """One line of the results table: the PDMS summary (fractions) and open-loop L2 (metres)."""

    method: str
    summary: dict[str, Any]
    l2: dict[str, float] = field(default_factory=dict)


def format_rows(rows: list[Row]) -> str:
    width = max(len(r.method) for r in rows) + 2
    head = f"{'Method':<{width}}" + "".join(f"{name:>8}" for name, _ in COLUMNS) + f"{'L2 (m)':>9}{'scored':>9}"
    lines = [head, "-" * len(head)]
    for r in rows:
        s = r.summary
        vals = "".join(f"{100.0 * s[key]:8.{1 if key == 'score' else 2}f}" for _, key in COLUMNS)
        lines.append(f"{r.method:<{width}}{vals}{r.l2.get('l2_avg', float('nan')):9.2f}{s['n_valid']:>5}/{s['n_scenes']:<3}")
    return "\n".join(lines)
