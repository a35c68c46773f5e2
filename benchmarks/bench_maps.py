"""Map benchmark: load time per bundled sample map, and queries per second at random on-lane poses.

    python benchmarks/bench_maps.py [--repeat 3] [--poses 300] [--files PATH ...]

Uses whatever map sources are installed (``geovla plugins``); a sample whose format has no source
is reported as skipped. Prints one line per map and a total.
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np

from geovla_core.maps import (
    MapError,
    allowed_manoeuvres,
    boundary_distances,
    ego_context,
    ego_lane,
    lane_position,
    load_map,
    merges_and_splits_ahead,
    next_intersection,
    road_shape_ahead,
    sample_maps,
)


def random_poses(rmap, n: int, rng: np.random.Generator) -> list[tuple[float, float, float]]:
    lanes = [lane for lane in rmap.lanes.values() if lane.drivable and lane.length > 1.0]
    poses = []
    for k in rng.integers(0, len(lanes), n):
        lane = lanes[k]
        s = float(rng.uniform(0.0, lane.length))
        x, y = lane.point_at(s)
        poses.append((float(x), float(y), float(lane.heading_at(s))))
    return poses


def rate(fn, poses) -> float:
    t0 = time.perf_counter()
    for p in poses:
        fn(p)
    return len(poses) / max(time.perf_counter() - t0, 1e-12)


def bench_queries(rmap, poses) -> dict[str, float]:
    matches = {p: ego_lane(rmap, p) for p in poses}
    on = [p for p in poses if matches[p] is not None]

    def with_match(q):
        return lambda p: q(rmap, matches[p].lane_id, matches[p].s)

    return {
        "ego_lane": rate(lambda p: ego_lane(rmap, p), poses),
        "lane_position": rate(lambda p: lane_position(rmap, matches[p].lane_id), on),
        "boundary_distances": rate(lambda p: boundary_distances(rmap, p, matches[p]), on),
        "road_shape_50m": rate(with_match(lambda m, i, s: road_shape_ahead(m, i, s, 50.0)), on),
        "next_intersection": rate(with_match(next_intersection), on),
        "merges_splits": rate(with_match(merges_and_splits_ahead), on),
        "manoeuvres": rate(with_match(allowed_manoeuvres), on),
        "ego_context(all)": rate(lambda p: ego_context(rmap, p), poses),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="loads per map (the best time is reported)")
    ap.add_argument("--poses", type=int, default=300, help="random on-lane poses per map for the query rates")
    ap.add_argument("--files", nargs="*", type=Path, help="maps to use instead of the bundled samples")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    files = args.files or sample_maps()
    print(f"{'map':46s} {'lanes':>6s} {'load ms':>9s} {'ego_lane/s':>11s} {'context/s':>10s}")
    totals = []
    for path in files:
        times = []
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                for _ in range(args.repeat):
                    t0 = time.perf_counter()
                    rmap = load_map(path)
                    times.append(time.perf_counter() - t0)
        except MapError as exc:
            print(f"{path.name:46s} skipped: {exc}")
            continue
        rates = bench_queries(rmap, random_poses(rmap, args.poses, rng))
        totals.append((path.name, min(times), rates))
        print(f"{path.name:46s} {len(rmap.lanes):6d} {1e3 * min(times):9.1f} {rates['ego_lane']:11.0f} "
              f"{rates['ego_context(all)']:10.0f}")
    if not totals:
        return
    print("\nqueries per second (median over maps):")
    for key in totals[0][2]:
        print(f"  {key:20s} {np.median([r[key] for _, _, r in totals]):10.0f}")
    print(f"total load time of {len(totals)} maps: {1e3 * sum(t for _, t, _ in totals):.1f} ms")


if __name__ == "__main__":
    main()
