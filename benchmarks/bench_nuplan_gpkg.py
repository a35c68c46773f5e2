"""nuPlan GeoPackage reading: the plugin's sqlite3 + shapely-WKB reader against GDAL (pyogrio), same file,
same process (``python benchmarks/bench_nuplan_gpkg.py [--roadblocks 800] [--repeat 3]``).

Writes a nuPlan-schema map with GDAL (pyogrio, the plugin's test extra): a chain of ``--roadblocks``
two-lane roadblocks 50 m long joined by lane connectors, baselines and boundaries sampled every metre as
nuPlan's are. Times (best of ``--repeat``): every layer read by ``read_geopackage``; every layer read by
``pyogrio.raw.read`` with its WKB parsed by shapely (GDAL's path without geopandas); the whole
``load_nuplan_map`` (read, schema check, RoadMap build). Prints the ratios.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import LineString, box

LAYERS = ["meta", "lanes_polygons", "lane_connectors", "baseline_paths", "boundaries",
          "gen_lane_connectors_scaled_width_polygons", "lane_groups_polygons", "lane_group_connectors", "intersections"]


def _line(x0: float, x1: float, y: float) -> LineString:
    n = max(int(abs(x1 - x0)), 1) + 1
    return LineString(np.column_stack([np.linspace(x0, x1, n), np.full(n, y)]))


def write_map(path: Path, roadblocks: int) -> dict[str, int]:
    import pyogrio.raw
    import pyproj

    rows: dict[str, list[dict]] = {k: [] for k in LAYERS[1:]}
    ox, oy = 331000.0, 4689000.0
    fid = iter(range(100000, 10_000_000))
    for r in range(roadblocks):
        x0 = r * 60.0
        rows["lane_groups_polygons"].append({"fid": r + 1, "geometry": box(x0, -7, x0 + 50, 0)})
        for k, yc in enumerate((-1.75, -5.25)):
            lane = 10 * (r + 1) + k
            lb, rb = next(fid), next(fid)
            rows["boundaries"] += [{"fid": lb, "boundary_type_fid": 2 if k == 0 else 0, "geometry": _line(x0, x0 + 50, yc + 1.75)},
                                   {"fid": rb, "boundary_type_fid": 0 if k == 0 else 2, "geometry": _line(x0, x0 + 50, yc - 1.75)}]
            rows["baseline_paths"].append({"fid": next(fid), "lane_fid": float(lane), "lane_connector_fid": np.nan,
                                           "geometry": _line(x0, x0 + 50, yc)})
            rows["lanes_polygons"].append({"fid": lane, "lane_fid": lane, "lane_group_fid": r + 1, "lane_index": k,
                                           "speed_limit_mps": 13.41, "left_boundary_fid": lb, "right_boundary_fid": rb,
                                           "geometry": box(x0, yc - 1.75, x0 + 50, yc + 1.75)})
            if r + 1 < roadblocks:
                c = 5_000_000 + lane
                lb2, rb2 = next(fid), next(fid)
                rows["boundaries"] += [{"fid": lb2, "boundary_type_fid": 3, "geometry": _line(x0 + 50, x0 + 60, yc + 1.75)},
                                       {"fid": rb2, "boundary_type_fid": 3, "geometry": _line(x0 + 50, x0 + 60, yc - 1.75)}]
                rows["baseline_paths"].append({"fid": next(fid), "lane_fid": np.nan, "lane_connector_fid": float(c),
                                               "geometry": _line(x0 + 50, x0 + 60, yc)})
                rows["lane_connectors"].append({"fid": c, "exit_lane_fid": lane, "entry_lane_fid": lane + 10,
                                                "lane_group_connector_fid": 4_000_000 + r, "intersection_fid": 3_000_000 + r,
                                                "speed_limit_mps": 13.41, "geometry": _line(x0 + 50, x0 + 60, yc)})
                rows["gen_lane_connectors_scaled_width_polygons"].append(
                    {"fid": next(fid), "lane_connector_fid": c, "left_boundary_fid": lb2, "right_boundary_fid": rb2,
                     "geometry": box(x0 + 50, yc - 1.75, x0 + 60, yc + 1.75)})
        if r + 1 < roadblocks:
            rows["intersections"].append({"fid": 3_000_000 + r, "intersection_type_fid": 1,
                                          "geometry": box(x0 + 50, -7, x0 + 60, 0)})
            rows["lane_group_connectors"].append({"fid": 4_000_000 + r, "from_lane_group_fid": r + 1,
                                                  "to_lane_group_fid": r + 2, "geometry": box(x0 + 50, -7, x0 + 60, 0)})
    if path.exists():
        path.unlink()
    pyogrio.raw.write(path, None, [np.array(["projectedCoordSystem"], dtype=object), np.array(["EPSG:32619"], dtype=object)],
                      ["key", "value"], layer="meta", driver="GPKG")
    crs = pyproj.CRS.from_epsg(32619).to_wkt()
    for name, rs in rows.items():
        cols = [k for k in rs[0] if k != "geometry"]
        geoms = [shapely.transform(r["geometry"], lambda xy: xy + (ox, oy)) for r in rs]
        data = [np.array([r[c] for r in rs]) for c in cols]
        pyogrio.raw.write(path, np.array(shapely.to_wkb(geoms), dtype=object), data, cols, layer=name, driver="GPKG",
                          geometry_type=rs[0]["geometry"].geom_type, crs=crs)
    return {k: len(v) for k, v in rows.items()}


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--roadblocks", type=int, default=800)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    import pyogrio
    import pyogrio.raw

    from geovla_plugin_nuplan import load_nuplan_map, read_geopackage

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "map.gpkg"
        counts = write_map(path, args.roadblocks)
        print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        print(f"map: {path.stat().st_size / 1e6:.1f} MB, rows {counts}")

        def gdal() -> None:
            for name in LAYERS:
                _, _, geom, _ = pyogrio.raw.read(path, layer=name)
                if geom is not None:
                    shapely.from_wkb(geom)

        ours = best(lambda: read_geopackage(path, LAYERS), args.repeat)
        theirs = best(gdal, args.repeat)
        full = best(lambda: load_nuplan_map(path), args.repeat)
        print(f"read_geopackage (sqlite3 + shapely WKB): {ours * 1e3:8.1f} ms")
        print(f"pyogrio.raw.read + shapely.from_wkb:      {theirs * 1e3:8.1f} ms  (GDAL {pyogrio.__gdal_version_string__})")
        print(f"ratio GDAL / ours: {theirs / ours:.2f}")
        print(f"load_nuplan_map (read + RoadMap, {counts['lanes_polygons']} lanes + {counts['lane_connectors']} connectors): "
              f"{full * 1e3:8.1f} ms")


if __name__ == "__main__":
    main()
