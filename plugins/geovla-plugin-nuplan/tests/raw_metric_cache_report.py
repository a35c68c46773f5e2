"""Per-scene deviations of the rebuilt metric caches from NAVSIM's own (the table in
docs/experiments/2026-12-16-pdm-closed-from-raw.md): ``python plugins/geovla-plugin-nuplan/tests/raw_metric_cache_report.py``."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import shapely

sys.path.insert(0, str(Path(__file__).resolve().parent))

import test_raw_metric_cache as T  # noqa: E402
from geovla_core.scoring import PDMScorer, ScoringScene  # noqa: E402
from geovla_core.scoring.ego_box import box_coords  # noqa: E402
from geovla_core.scoring.engine import PreparedScene  # noqa: E402
from geovla_core.scoring.reference_planner import plan_reference  # noqa: E402
from geovla_plugin_nuplan.pdm_map import starting_lane  # noqa: E402

COLS = {"no_at_fault_collisions": "nc", "drivable_area_compliance": "dac", "ego_progress": "ep",
        "time_to_collision_within_bound": "ttc", "comfort": "comfort", "driving_direction_compliance": "ddc",
        "score": "score"}


def main() -> None:
    print("| set | token | PDM-Closed from cache inputs [m] | PDM-Closed from raw [m] | centreline [m] | "
          "observation boxes [m] | route / drivable / obs tokens | CV metrics | human metrics |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in T.SETS:
        built = T.scenes(name)
        api = T.map_api(name)
        ref = T._navsim_scores(name)
        scoring = [raw.to_scoring_scene() for raw, _ in built.values()]
        cv = PDMScorer().score(scoring, {t: {"poses": r.constant_velocity_poses(), "interval_length": 0.5}
                                         for t, (r, _) in built.items()})
        hu = PDMScorer().score(scoring, {t: {"poses": r.expert_poses, "interval_length": 0.5}
                                         for t, (r, _) in built.items()})
        score_dev = {}
        for agent, res in (("constant_velocity_agent", cv), ("human_agent", hu)):
            for s in res.scenes:
                score_dev[(agent, s.token)] = max(abs(getattr(s, a) - float(ref[(agent, s.token)][c]))
                                                  for c, a in COLS.items())
        for token, (raw, mc) in sorted(built.items()):
            cs = mc.to_scoring_scene()
            lanes = {i: api.lanes.get(i) or api.connectors[i] for i in mc.route_lane_ids}
            lane = starting_lane(np.array([mc.ego.x, mc.ego.y, mc.ego.heading]), np.array(mc.ego_center[:2]),
                                 (list(mc.drivable_tokens), list(mc.drivable_layers), list(mc.drivable_polygons)), lanes)
            at_t0 = tuple(t for t in cs.tracks if np.isfinite(t.states[0]).all())
            a = plan_reference(PreparedScene.build(ScoringScene(
                token=token, polygons=cs.polygons, route_lane_ids=cs.route_lane_ids, centerline=cs.centerline,
                ego=cs.ego, tracks=at_t0, speed_limit_mps=lane.speed_limit_mps)))
            dev_a = np.abs(a[:, :2] - mc.trajectory[:, :2]).max()
            dev_b = np.abs(raw.trajectory[:, :2] - mc.trajectory[:, :2]).max()
            dev_cl = np.abs(raw.centerline - mc.centerline).max()
            tracks = {t.token: t for t in raw.tracks}
            dev_obs, tokens_ok = 0.0, True
            for i, (toks, polys) in enumerate(zip(mc.observation_tokens, mc.observation_polygons)):
                tokens_ok &= sorted(toks) == sorted(t for t, tr in tracks.items() if np.isfinite(tr.states[i]).all())
                for tok, p in zip(toks, polys):
                    tr = tracks[tok]
                    s = tr.states[i]
                    mine = box_coords(s[None, :2], s[None, 2], tr.length / 2, tr.width / 2)[0, :4]
                    dev_obs = max(dev_obs, np.abs(mine - shapely.get_coordinates(p)[:4]).max())
            same = (raw.route_lane_ids == list(mc.route_lane_ids) and raw.pdm_map.drivable_tokens == list(mc.drivable_tokens)
                    and raw.pdm_map.drivable_layers == list(mc.drivable_layers) and tokens_ok)
            print(f"| {name} | `{token}` | {dev_a:.1e} | {dev_b:.1e} | {dev_cl:.1e} | {dev_obs:.1e} | "
                  f"{'equal' if same else 'DIFFERENT'} | {score_dev[('constant_velocity_agent', token)]:.1e} | "
                  f"{score_dev[('human_agent', token)]:.1e} |")


if __name__ == "__main__":
    main()
