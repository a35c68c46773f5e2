"""How far the scorer's sampling of an off-grid stored PDM-Closed trajectory is from NAVSIM's (the off-grid table in
docs/experiments/2026-12-24-navsim-precision.md): ``python adapters/geovla-adapter-navsim/tests/offgrid_sampling_report.py``.

Each cache's trajectory is resampled at other times (``test_reference_sampling._off_grid``), then scored twice with a
standing-still agent: as the adapter hands it to the scorer (the stored states with their own times,
``ScoringScene.reference_time_us``; before that field the adapter put them on the 0.1 s grid first, the "before"
table), and with the simulator given NAVSIM's own ``get_trajectory_as_array`` of the stored states
(``navsim_pdm_states``) instead. Now all zero: ``test_reference_sampling`` asserts the same, bit for bit."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import test_reference_sampling as T  # noqa: E402
import geovla_core.scoring.pdms as pdms  # noqa: E402
from geovla_adapter_navsim.metric_cache import iter_metric_cache  # noqa: E402
from geovla_core.scoring import PDMScorer  # noqa: E402
from geovla_core.scoring.trajectory import sample_times_us  # noqa: E402

METRICS = ("nc", "dac", "ep", "ttc", "comfort", "ddc", "score")


def score(cache, navsim_sampling: bool):
    original = pdms.reference_proposal_states_many
    if navsim_sampling:
        pdms.reference_proposal_states_many = lambda egos, refs, times=None: [T.navsim_pdm_states(cache)]
    try:
        agent = {cache.token: {"poses": np.zeros((8, 3)), "interval_length": 0.5}}
        return PDMScorer().score([cache.to_scoring_scene()], agent).scenes[0]
    finally:
        pdms.reference_proposal_states_many = original


def main() -> None:
    print("| caches | t0 query offsets [us] | stored at | max pose diff [m] | max state diff | "
          + " | ".join(METRICS) + " |")
    print("|---|---|---|---|---|" + "---|" * len(METRICS))
    for root in ("navsim-metric-cache/metric_cache", "real-caches/navsim-raw-b/metric_cache"):
        caches = list(iter_metric_cache(T.DATA / root))
        offsets = sorted({int(d) for c in caches
                          for d in sample_times_us(c.ego.time_us) - (c.ego.time_us + np.arange(41) * 100_000)})
        for step_us, n in ((70_000, 64), (33_333, 130), (130_000, 40)):
            pose, state, dev = 0.0, 0.0, dict.fromkeys(METRICS, 0.0)
            for c0 in caches:
                c = T._off_grid(c0, step_us, n)
                diff = np.abs(T.simulator_input(c) - T.navsim_pdm_states(c))
                pose, state = max(pose, float(diff[:, :2].max())), max(state, float(diff.max()))
                a, b = score(c, False), score(c, True)
                dev = {m: max(dev[m], abs(getattr(a, m) - getattr(b, m))) for m in METRICS}
            print(f"| {root.split('/')[0]} ({len(caches)}) | {offsets} | {step_us / 1000:g} ms x {n} | {pose:.2g} | "
                  f"{state:.2g} | "
                  + " | ".join(f"{dev[m]:.2g}" for m in METRICS) + " |")


if __name__ == "__main__":
    main()
