"""How closely NAVSIM-built geovla scenes score as NAVSIM, in memory and after a store / re-read round trip
(the table in docs/experiments/2026-12-24-navsim-precision.md):
``python plugins/geovla-plugin-nuplan/tests/navsim_precision_report.py``.

Per raw set (``navsim-raw``: 1 scene, ``navsim-raw-b``: 20), the human agent (the logged expert) and NAVSIM's
constant-velocity agent are scored through the generic scene conversion: on the scenes as built, and on the
scene dataset ``geovla scenes build --source navsim`` writes, re-read as ``geovla evaluate --scenes`` reads it.
Each metric cell is the largest |geovla - NAVSIM ``scores.csv``| over the set's scenes; "bit-equal to raw cache"
counts the (scene, metric) values equal bit for bit to those of the metric caches rebuilt from the same raw files
(``raw_metric_cache``, the path whose inputs equal NAVSIM's own caches); the last column is the size of the
dataset's ``scenes.jsonl``.
"""

from __future__ import annotations

import csv
import sys
import tempfile
from pathlib import Path

import numpy as np

from geovla_core.scenes.sources import build_from_source
from geovla_core.scoring import PDMScorer, load_scenes
from geovla_core.scoring.from_scene import human_predictions, scoring_scene
from geovla_plugin_nuplan.navsim_scenes import iter_navsim_scenes

DATA = Path(__file__).resolve().parent / "data"
SETS = ("navsim-raw", "navsim-raw-b")
COLUMNS = {"nc": "no_at_fault_collisions", "dac": "drivable_area_compliance", "ep": "ego_progress",
           "ttc": "time_to_collision_within_bound", "comfort": "comfort", "ddc": "driving_direction_compliance",
           "score": "score"}


def navsim_scores(name: str) -> dict[tuple[str, str], dict[str, float]]:
    """``(agent, token) -> {metric: value}`` of the set's ``scores.csv`` (NAVSIM's own run_pdm_score)."""
    with open(DATA / name / "scores.csv", newline="") as f:
        return {(r["agent"], r["token"]): {a: float(r[c]) for a, c in COLUMNS.items()}
                for r in csv.DictReader(f) if r["token"] != "average"}


def constant_velocity_predictions(scenes) -> dict[str, dict]:
    """NAVSIM's ``ConstantVelocityAgent`` on each scene's ego velocity (float32 in NAVSIM's ``EgoStatus``)."""
    out = {}
    for s in scenes:
        v = np.array([s.ego.vx, s.ego.vy], dtype=np.float32)
        speed = float(np.float64((v ** 2).sum(-1)) ** 0.5)
        out[s.token] = {"poses": np.array([[float((i + 1) * 0.5) * speed, 0.0, 0.0] for i in range(8)], np.float32),
                        "interval_length": 0.5}
    return out


def scores(scenes) -> dict[str, dict[str, dict[str, float]]]:
    """``agent -> token -> metric -> value`` for NAVSIM's two agents on ``scenes``."""
    out = {}
    for agent, preds in (("human_agent", human_predictions(scenes)),
                         ("constant_velocity_agent", constant_velocity_predictions(scenes))):
        result = PDMScorer().score(scenes, preds)
        assert all(s.valid for s in result.scenes), [s.reason for s in result.scenes if not s.valid]
        out[agent] = {s.token: {m: getattr(s, m) for m in COLUMNS} for s in result.scenes}
    return out


def raw_cache_scenes(name: str):
    """The metric caches rebuilt from the raw files (``geovla evaluate --metric-cache <raw data>``)."""
    from geovla_plugin_nuplan.map_api import MapAPI
    from geovla_plugin_nuplan.nuplan_map import find_map_file, read_nuplan_layers
    from geovla_plugin_nuplan.raw_metric_cache import build_metric_cache, log_scenes

    api = MapAPI(read_nuplan_layers(find_map_file(DATA / name / "maps", "us-ma-boston")))
    logs = sorted((DATA / name / "navsim_logs" / "synthetic").glob("*.pkl"))
    return [build_metric_cache(frames, api).to_scoring_scene() for log in logs for frames in log_scenes(log)]


def main() -> None:
    print("| set | scenes | agent | scored from | " + " | ".join(COLUMNS) + " | bit-equal to raw cache | "
          "scenes.jsonl bytes |")
    print("|---|---|---|---|" + "---|" * len(COLUMNS) + "---|---|")
    for name in SETS:
        ref = navsim_scores(name)
        memory = [scoring_scene(r.scene) for r in iter_navsim_scenes(DATA / name, "synthetic")]
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "scenes"
            build_from_source("navsim", out, data=DATA / name, split="synthetic")
            stored = load_scenes(out)
            size = (out / "scenes.jsonl").stat().st_size
        raw = scores(raw_cache_scenes(name))
        for where, scenes, nbytes in (("raw metric cache", None, ""), ("memory", memory, ""),
                                      ("stored", stored, str(size))):
            got = raw if scenes is None else scores(scenes)
            for agent, per in got.items():
                dev = {m: max(abs(v[m] - ref[(agent, t)][m]) for t, v in per.items()) for m in COLUMNS}
                same = sum(v[m] == raw[agent][t][m] for t, v in per.items() for m in COLUMNS)
                cells = " | ".join(f"{dev[m]:.3g}" for m in COLUMNS)
                print(f"| {name} | {len(per)} | {agent} | {where} | {cells} | {same}/{len(per) * len(COLUMNS)} "
                      f"| {nbytes} |")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
