"""Tables of ``geovla reproduce``: every row's metrics (mean over seeds) on both held-out sets, each row
minus its planner's baseline with a 95 % paired bootstrap interval over scenes and seeds."""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from .stats import paired_bootstrap, score_matrix

PLANNER_LABELS = {"recogdrive": "ReCogDrive", "dynvla": "DynVLA"}
METRICS = (("NC", "nc"), ("DAC", "dac"), ("TTC", "ttc"), ("C", "comfort"), ("EP", "ep"), ("PDMS", "score"))
ROW_LABELS = {
    "table1": {("baseline", "none"): "{planner}", ("static", "none"): "{planner} + Geo-VLA"},
    "table2": {("baseline", "none"): "Baseline", ("baseline", "hdmap"): "HD map encoder",
               ("baseline", "lanes"): "Lane detection", ("static", "none"): "Geo-QA (Geo-VLA)"},
    "table3": {("baseline", "none"): "None", ("dynamic", "none"): "Dynamic", ("static", "none"): "Static"},
}
TITLES = {"table1": "Table 1: planners with and without Geo-VLA",
          "table2": "Table 2: geometry variants (decoder-side alternatives vs Geo-VLA)",
          "table3": "Table 3: static vs dynamic Geo-QA", "probe": "Appendix C: QA probe (objective probe score, 0-100)"}


def _mean(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def row_stats(results: Sequence[Mapping[str, Any]], baseline: Sequence[Mapping[str, Any]] | None, set_name: str,
              draws: int) -> dict[str, Any]:
    """One row on one set: metric means over seeds, L2, and (with ``baseline``, one result per seed in the
    same order) the paired PDMS difference with its interval."""
    items = [r["sets"][set_name] for r in results]
    out: dict[str, Any] = {k: _mean([it["summary"][k] for it in items]) for _, k in METRICS}
    out["l2"] = _mean([it["l2"] for it in items])
    out["seeds"] = len(items)
    out["invalid"] = int(sum(it["n_scenes"] - it["n_valid"] for it in items))
    if baseline is not None:
        tokens = sorted(items[0]["scores"])
        mine = score_matrix([{t: np.nan if v is None else v for t, v in it["scores"].items()} for it in items], tokens)
        base_items = [b["sets"][set_name] for b in baseline]
        ref = score_matrix([{t: np.nan if v is None else v for t, v in it["scores"].items()} for it in base_items], tokens)
        d, lo, hi = paired_bootstrap(mine - ref, draws)
        out["pdms_minus_baseline"] = {"mean": d, "ci95": [lo, hi], "scenes": len(tokens), "seeds": len(items)}
        t_mine = [r.get("inference_s", {}).get(set_name) for r in results]
        t_base = [b.get("inference_s", {}).get(set_name) for b in baseline]
        ratios = [a / b for a, b in zip(t_mine, t_base) if a and b]
        out["inference_ratio"] = float(np.median(ratios)) if ratios else None
    return out


def build_table(table: str, groups: Sequence[tuple[str, list[tuple[str, str]]]],
                results: Mapping[tuple[str, str, str], list[dict[str, Any]]], sets: Sequence[str],
                draws: int) -> dict[str, Any]:
    """``results[(planner, condition, variant)]``: the runs of every seed, in seed order."""
    out: dict[str, Any] = {"title": TITLES[table], "sets": {}}
    for set_name in sets:
        rows = []
        for planner, row_keys in groups:
            base = results[(planner, "baseline", "none")]
            for condition, variant in row_keys:
                runs = results[(planner, condition, variant)]
                is_base = (condition, variant) == ("baseline", "none")
                stats = row_stats(runs, None if is_base else base, set_name, draws)
                if table == "table3" and condition == "static":  # the paper's comparison: static vs dynamic QA
                    versus = row_stats(runs, results[(planner, "dynamic", "none")], set_name, draws)
                    stats["pdms_minus_dynamic"] = versus["pdms_minus_baseline"]
                label = ROW_LABELS[table][(condition, variant)].format(planner=_label(planner))
                rows.append({"planner": _label(planner), "row": label, "condition": condition, "variant": variant, **stats})
        out["sets"][set_name] = rows
    return out


def _label(planner: str) -> str:
    return PLANNER_LABELS.get(planner, planner)


def _f(v: float | None, scale: float = 100.0, digits: int = 2) -> str:
    return "n/a" if v is None else f"{scale * v:.{digits}f}"


def markdown_table(table: str, data: Mapping[str, Any], set_titles: Mapping[str, str],
                   reference: Mapping[str, Mapping[str, Any]] | None = None) -> str:
    lines = [f"### {data['title']}", ""]
    overhead = table == "table2"
    for set_name, rows in data["sets"].items():
        seeds = rows[0]["seeds"] if rows else 0
        lines += [f"**{set_titles[set_name]}** (mean of {seeds} seeds; NAVSIM v1.1 PDM score, percent)", ""]
        head = ["Planner", "Row", *(n for n, _ in METRICS), "L2 (m)", "PDMS - baseline [95% CI]"]
        versus = table == "table3"
        if overhead:
            head.insert(2, "Inference time vs baseline")
        if versus:
            head.append("Static - Dynamic [95% CI]")
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in rows:
            delta = r.get("pdms_minus_baseline")
            d = "" if delta is None else f"{100 * delta['mean']:+.1f} [{100 * delta['ci95'][0]:+.1f}, {100 * delta['ci95'][1]:+.1f}]"
            cells = [r["planner"], r["row"], *(_f(r[k], digits=1 if k == "score" else 2) for _, k in METRICS),
                     _f(r["l2"], 1.0), d]
            if versus:
                v = r.get("pdms_minus_dynamic")
                cells.append("" if v is None else f"{100 * v['mean']:+.1f} [{100 * v['ci95'][0]:+.1f}, {100 * v['ci95'][1]:+.1f}]")
            if overhead:
                ratio = r.get("inference_ratio")
                cells.insert(2, "1.00x" if delta is None else ("n/a" if ratio is None else f"{ratio:.2f}x"))
            lines.append("| " + " | ".join(cells) + " |")
        if reference and set_name in reference:
            refs = ", ".join(f"{m} {100 * (v['summary']['score'] or 0):.1f}" for m, v in reference[set_name].items())
            lines += ["", f"Reference rows on this set: {refs}."]
        lines.append("")
    return "\n".join(lines)


def probe_table(runs: Mapping[str, list[dict[str, Any]]]) -> tuple[dict[str, Any], str]:
    data: dict[str, Any] = {"title": TITLES["probe"], "rows": []}
    lines = [f"### {TITLES['probe']}", "", "| Backbone | Static score | Dynamic score | seeds |", "|---|---|---|---|"]
    names = {"baseline": "Baseline (no Geo-QA)", "dynamic": "Dynamic QA", "static": "Static QA (Geo-VLA)"}
    for condition, items in runs.items():
        st = [it["scores"]["static"]["score"] for it in items]
        dy = [it["scores"]["dynamic"]["score"] for it in items]
        row = {"backbone": condition, "static": _mean(st), "dynamic": _mean(dy),
               "static_sd": float(np.std([v for v in st if v is not None])) if st else None,
               "dynamic_sd": float(np.std([v for v in dy if v is not None])) if dy else None, "seeds": len(items)}
        data["rows"].append(row)
        fmt = lambda m, s: "n/a" if m is None else f"{m:.1f} ± {s:.1f}"  # noqa: E731
        lines.append(f"| {names[condition]} | {fmt(row['static'], row['static_sd'])} | "
                     f"{fmt(row['dynamic'], row['dynamic_sd'])} | {len(items)} |")
    lines.append("")
    return data, "\n".join(lines)
