"""Writes small nuPlan-schema GeoPackages with GDAL (through pyogrio): an independent writer, so the
plugin's sqlite3 + WKB reader is tested against files it did not write.

The test map (EPSG:32619, local origin ORIGIN; lanes 3.5 m wide), in local coordinates:

* roadblock 1 eastbound, x 0..100: lane 11 (index 0, centre y -1.75), lane 12 (index 1, y -5.25);
  roadblock 2 westbound, x 100..0: lane 21 (y 1.75);
* intersection 9000 (x 100..120, y -7..3.5); roadblock 3 eastbound x 120..220: lanes 31 (y -1.75), 32 (y -5.25);
  roadblock 7 southbound x 116.5, y -12..-100: lane 71;
* connectors 2001 11->31, 2002 12->32 (lane group connector 1001: 1->3), 2003 12->71 right turn (1002: 1->7);
* crosswalk 6101 (x 90..95, y -7..3.5), walkway 6301 (y 3.5..5.5), car park 6401, stop polygon 6201;
* speed limits 13.41 m/s, lane 12 NULL, connector 2003 8.94; boundary types: centre line 501 solid (2,
  one row shared by lanes 11 and 21, who drive it in opposite directions), 11|12 dashed (0; lane 11's copy
  502 stored east-to-west), outer edges solid, connector sides 3.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pyproj
import shapely
from shapely.geometry import LineString, MultiPolygon, Polygon, box

ORIGIN = (331000.0, 4689000.0)
EPSG = 32619


def _arc(center, radius, a0, a1, n=24):
    t = np.linspace(a0, a1, n)
    return np.column_stack([center[0] + radius * np.cos(t), center[1] + radius * np.sin(t)])


def map_layers() -> dict[str, list[dict]]:
    """Layer name -> rows (``fid``, ``geometry`` in local metres, other columns)."""
    L = {}
    bnd = []  # boundaries

    def b(fid, pts, t):
        bnd.append({"fid": fid, "geometry": LineString(pts), "boundary_type_fid": t})

    b(501, [(0, 0), (100, 0)], 2)           # 11 left / 21 left (centre line)
    b(502, [(100, -3.5), (0, -3.5)], 0)      # 11 right, stored east-to-west (the reader orients it)
    b(503, [(0, -3.5), (100, -3.5)], 0)      # 12 left
    b(504, [(0, -7), (100, -7)], 2)          # 12 right
    b(505, [(100, 3.5), (0, 3.5)], 2)        # 21 right
    b(511, [(120, 0), (220, 0)], 2)
    b(512, [(120, -3.5), (220, -3.5)], 0)
    b(513, [(120, -3.5), (220, -3.5)], 0)
    b(514, [(120, -7), (220, -7)], 2)
    b(571, [(114.75, -12), (114.75, -100)], 2)   # 71 right (west side when driving south)
    b(572, [(118.25, -12), (118.25, -100)], 2)   # 71 left (east side)
    b(521, [(100, 0), (120, 0)], 3)
    b(522, [(100, -3.5), (120, -3.5)], 3)
    b(523, [(100, -3.5), (120, -3.5)], 3)
    b(524, [(100, -7), (120, -7)], 3)
    L["boundaries"] = bnd

    lanes = [
        {"fid": 11, "lane_fid": 11, "lane_group_fid": 1, "lane_index": 0, "speed_limit_mps": 13.41,
         "left_boundary_fid": 501, "right_boundary_fid": 502, "geometry": box(0, -3.5, 100, 0)},
        {"fid": 12, "lane_fid": 12, "lane_group_fid": 1, "lane_index": 1, "speed_limit_mps": None,
         "left_boundary_fid": 503, "right_boundary_fid": 504, "geometry": box(0, -7, 100, -3.5)},
        {"fid": 21, "lane_fid": 21, "lane_group_fid": 2, "lane_index": 0, "speed_limit_mps": 13.41,
         "left_boundary_fid": 501, "right_boundary_fid": 505, "geometry": box(0, 0, 100, 3.5)},
        {"fid": 31, "lane_fid": 31, "lane_group_fid": 3, "lane_index": 0, "speed_limit_mps": 13.41,
         "left_boundary_fid": 511, "right_boundary_fid": 512, "geometry": box(120, -3.5, 220, 0)},
        {"fid": 32, "lane_fid": 32, "lane_group_fid": 3, "lane_index": 1, "speed_limit_mps": 13.41,
         "left_boundary_fid": 513, "right_boundary_fid": 514, "geometry": box(120, -7, 220, -3.5)},
        {"fid": 71, "lane_fid": 71, "lane_group_fid": 7, "lane_index": 0, "speed_limit_mps": 11.18,
         "left_boundary_fid": 572, "right_boundary_fid": 571, "geometry": box(114.75, -100, 118.25, -12)},
    ]
    L["lanes_polygons"] = lanes
    turn_center = np.array([(100.0, -5.25), (107.0, -5.6), (112.5, -7.0), (115.6, -9.5), (116.5, -12.0)])
    turn_left = turn_center + np.array([[0, 1.75], [0.2, 1.7], [0.9, 1.5], [1.4, 1.0], [1.75, 0.0]])
    turn_right = turn_center - np.array([[0, 1.75], [0.2, 1.7], [0.9, 1.5], [1.4, 1.0], [1.75, 0.0]])
    L["baseline_paths"] = [
        {"fid": 3011, "lane_fid": 11.0, "lane_connector_fid": None, "geometry": LineString([(0, -1.75), (50, -1.75), (100, -1.75)])},
        {"fid": 3012, "lane_fid": 12.0, "lane_connector_fid": None, "geometry": LineString([(0, -5.25), (100, -5.25)])},
        {"fid": 3021, "lane_fid": 21.0, "lane_connector_fid": None, "geometry": LineString([(100, 1.75), (0, 1.75)])},
        {"fid": 3031, "lane_fid": 31.0, "lane_connector_fid": None, "geometry": LineString([(120, -1.75), (220, -1.75)])},
        {"fid": 3032, "lane_fid": 32.0, "lane_connector_fid": None, "geometry": LineString([(120, -5.25), (220, -5.25)])},
        {"fid": 3071, "lane_fid": 71.0, "lane_connector_fid": None, "geometry": LineString([(116.5, -12), (116.5, -100)])},
        {"fid": 3201, "lane_fid": None, "lane_connector_fid": 2001.0, "geometry": LineString([(100, -1.75), (120, -1.75)])},
        {"fid": 3202, "lane_fid": None, "lane_connector_fid": 2002.0, "geometry": LineString([(100, -5.25), (120, -5.25)])},
        {"fid": 3203, "lane_fid": None, "lane_connector_fid": 2003.0, "geometry": LineString(turn_center)},
    ]
    L["lane_connectors"] = [
        {"fid": 2001, "exit_lane_fid": 11, "entry_lane_fid": 31, "lane_group_connector_fid": 1001,
         "intersection_fid": 9000, "speed_limit_mps": 13.41, "traffic_light_stop_line_fids": "",
         "geometry": LineString([(100, -1.75), (120, -1.75)])},
        {"fid": 2002, "exit_lane_fid": 12, "entry_lane_fid": 32, "lane_group_connector_fid": 1001,
         "intersection_fid": 9000, "speed_limit_mps": 13.41, "traffic_light_stop_line_fids": "",
         "geometry": LineString([(100, -5.25), (120, -5.25)])},
        {"fid": 2003, "exit_lane_fid": 12, "entry_lane_fid": 71, "lane_group_connector_fid": 1002,
         "intersection_fid": 9000, "speed_limit_mps": 8.94, "traffic_light_stop_line_fids": "",
         "geometry": LineString(turn_center)},
    ]
    bnd += [{"fid": 531, "geometry": LineString(turn_left), "boundary_type_fid": 3},
            {"fid": 532, "geometry": LineString(turn_right), "boundary_type_fid": 3}]
    L["gen_lane_connectors_scaled_width_polygons"] = [
        {"fid": 7001, "lane_connector_fid": 2001, "left_boundary_fid": 521, "right_boundary_fid": 522,
         "geometry": box(100, -3.5, 120, 0)},
        {"fid": 7002, "lane_connector_fid": 2002, "left_boundary_fid": 523, "right_boundary_fid": 524,
         "geometry": box(100, -7, 120, -3.5)},
        {"fid": 7003, "lane_connector_fid": 2003, "left_boundary_fid": 531, "right_boundary_fid": 532,
         "geometry": Polygon(np.vstack([turn_left, turn_right[::-1]]))},
    ]
    L["lane_groups_polygons"] = [{"fid": 1, "geometry": box(0, -7, 100, 0)}, {"fid": 2, "geometry": box(0, 0, 100, 3.5)},
                                 {"fid": 3, "geometry": box(120, -7, 220, 0)},
                                 {"fid": 7, "geometry": box(114.75, -100, 118.25, -12)}]
    L["lane_group_connectors"] = [
        {"fid": 1001, "from_lane_group_fid": 1, "to_lane_group_fid": 3, "intersection_fid": 9000, "geometry": box(100, -7, 120, 0)},
        {"fid": 1002, "from_lane_group_fid": 1, "to_lane_group_fid": 7, "intersection_fid": 9000,
         "geometry": L["gen_lane_connectors_scaled_width_polygons"][2]["geometry"]},
    ]
    L["intersections"] = [{"fid": 9000, "intersection_type_fid": 1, "geometry": box(100, -12, 120, 3.5)}]
    L["crosswalks"] = [{"fid": 6101, "geometry": box(90, -7, 95, 3.5)}]
    L["walkways"] = [{"fid": 6301, "geometry": box(0, 3.5, 100, 5.5)}]
    L["carpark_areas"] = [{"fid": 6401, "geometry": box(30, 5.5, 60, 25)}]
    L["stop_polygons"] = [{"fid": 6201, "stop_polygon_type_fid": 1, "geometry": box(98, -7, 100, 0)}]
    drivable = shapely.union_all([r["geometry"] for r in lanes] + [box(100, -12, 120, 3.5)])
    L["drivable_area"] = [{"fid": 6501, "geometry": MultiPolygon([drivable] if drivable.geom_type == "Polygon" else list(drivable.geoms))}]
    return L


def _to_world(geom, origin=ORIGIN):
    return shapely.transform(geom, lambda xy: xy + np.asarray(origin))


def write_gpkg(path: str | Path, *, layers: dict[str, list[dict]] | None = None, meta_crs: str | None = f"EPSG:{EPSG}",
               store_epsg: int | None = EPSG, drop: tuple[str, ...] = ()) -> Path:
    """Write the test map (or ``layers``) as a GeoPackage with pyogrio/GDAL.

    ``store_epsg``: the CRS the geometry is stored in (4326 stores lon/lat, as if the file kept
    geographic coordinates; None stores it with no CRS); ``meta_crs``: the ``meta`` row (None: no row).
    """
    import pyogrio.raw

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists():
        path.unlink()
    layers = map_layers() if layers is None else layers
    to_store = None
    if store_epsg not in (None, EPSG):
        to_store = pyproj.Transformer.from_crs(EPSG, store_epsg, always_xy=True)
    crs_wkt = None if store_epsg is None else pyproj.CRS.from_epsg(store_epsg).to_wkt()
    keys = [("key", "value")]
    meta_rows = [("projectedCoordSystem", meta_crs)] if meta_crs else [("version", "test")]
    pyogrio.raw.write(path, None, [np.array([r[0] for r in meta_rows], dtype=object),
                                   np.array([r[1] for r in meta_rows], dtype=object)],
                      list(keys[0]), layer="meta", driver="GPKG")
    for name, rows in layers.items():
        if name in drop:
            continue
        geoms = [_to_world(r["geometry"]) for r in rows]
        if to_store is not None:
            geoms = [shapely.transform(g, lambda xy: np.column_stack(to_store.transform(xy[:, 0], xy[:, 1]))) for g in geoms]
        cols = [k for k in rows[0] if k != "geometry"] if rows else ["fid"]
        data, masks = [], []
        for c in cols:
            vals = [r[c] for r in rows]
            mask = np.array([v is None for v in vals], dtype=bool)
            if all(isinstance(v, (int, np.integer)) or v is None for v in vals) and not all(v is None for v in vals):
                arr = np.array([0 if v is None else v for v in vals], dtype=np.int64)
            elif all(isinstance(v, (int, float)) or v is None for v in vals):
                arr = np.array([np.nan if v is None else v for v in vals], dtype=np.float64)
            else:
                arr = np.array(["" if v is None else str(v) for v in vals], dtype=object)
            data.append(arr)
            masks.append(mask if mask.any() else None)
        gtype = rows[0]["geometry"].geom_type if rows else "Polygon"
        with warnings.catch_warnings():  # "crs was not provided" is the point of store_epsg=None
            warnings.simplefilter("ignore", UserWarning)
            pyogrio.raw.write(path, np.array(shapely.to_wkb(geoms), dtype=object), data, cols, field_mask=masks,
                              layer=name, driver="GPKG", geometry_type=gtype, crs=crs_wkt)
    return path


def write_maps_root(root: str | Path, location: str = "us-ma-boston", version: str = "9.12.1817", **kw) -> Path:
    """A nuPlan maps root: ``nuplan-maps-v1.0.json`` and ``<location>/<version>/map.gpkg``."""
    import json

    root = Path(root)
    write_gpkg(root / location / version / "map.gpkg", **kw)
    (root / "nuplan-maps-v1.0.json").write_text(json.dumps({location: {"version": version, "layers": {}}}))
    return root
