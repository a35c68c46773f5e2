"""Figures of ``geovla reproduce``: the forest plot of every row minus its baseline, and the paper's qualitative
figure (drawn by :mod:`geovla_core.quickstart.figures`, which the quickstart shares)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

from ..quickstart.figures import (curved_scene_indices, draw_agents, draw_qualitative, is_turning_or_curved,
                                  pyplot_agg, save_figure)


def draw_differences(rows: Sequence[Mapping[str, Any]], out: Path, title: str) -> Path | None:
    """Forest plot: each row's PDMS minus its baseline with the 95 % interval, one marker per held-out set."""
    plt = pyplot_agg()
    items = [r for r in rows if r.get("pdms_minus_baseline")]
    if not items:
        return None
    fig, ax = plt.subplots(figsize=(7, 0.5 * len(items) + 1.5))
    for y, r in enumerate(items):
        d = r["pdms_minus_baseline"]
        colour = {"same_map": "#1f77b4", "held_out_maps": "#d62728"}.get(r.get("set"), "black")
        ax.errorbar(100 * d["mean"], y, xerr=[[100 * (d["mean"] - d["ci95"][0])], [100 * (d["ci95"][1] - d["mean"])]],
                    fmt="o", color=colour, capsize=3, label=r.get("set_title"))
    ax.axvline(0, color="gray", lw=1)
    ax.set_yticks(range(len(items)))
    ax.set_yticklabels([f"{r['planner']}: {r['row']}" for r in items], fontsize=8)
    ax.set_xlabel("PDMS minus baseline (points, 95% paired bootstrap CI over scenes and seeds)", fontsize=8)
    ax.set_ylabel("row", fontsize=8)
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    ax.legend(uniq.values(), uniq.keys(), fontsize=7, loc="best")
    ax.set_title(title, fontsize=9)
    return save_figure(fig, out)


__all__ = ["curved_scene_indices", "draw_agents", "draw_differences", "draw_qualitative", "is_turning_or_curved"]
