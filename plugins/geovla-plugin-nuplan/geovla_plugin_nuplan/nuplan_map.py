"""nuPlan map files: the GeoPackage's layers in the map's projected CRS (what nuplan-devkit's
``GPKGMapsDB`` gives its map API), and the maps root (``nuplan-maps-v1.0.json``,
``<location>/<version>/map.gpkg``).

nuplan-devkit reads the ``meta`` layer's ``projectedCoordSystem`` (e.g. ``EPSG:32619``) and calls
``to_crs`` on every vector layer; :func:`read_nuplan_layers` does the same with pyproj, and skips the
transform where a layer is already stored in that CRS.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely

from geovla_core.errors import MapError

from .gpkg import GeoPackage, Layer, read_geopackage

__all__ = ["NuPlanLayers", "REQUIRED_LAYERS", "OPTIONAL_LAYERS", "read_nuplan_layers", "find_map_file",
           "map_locations", "MAPS_INDEX"]

MAPS_INDEX = "nuplan-maps-v1.0.json"

#: layer -> the columns the reader needs (besides ``fid`` and the geometry)
REQUIRED_LAYERS: dict[str, tuple[str, ...]] = {
    "meta": ("key", "value"),
    "lanes_polygons": ("lane_group_fid", "lane_index", "speed_limit_mps", "left_boundary_fid", "right_boundary_fid"),
    "lane_connectors": ("exit_lane_fid", "entry_lane_fid", "lane_group_connector_fid", "intersection_fid",
                        "speed_limit_mps"),
    "baseline_paths": ("lane_fid", "lane_connector_fid"),
    "boundaries": ("boundary_type_fid",),
    "gen_lane_connectors_scaled_width_polygons": ("lane_connector_fid", "left_boundary_fid", "right_boundary_fid"),
}
#: layers read when present (an absent one is empty): roadblocks and their connectors, junctions, areas
OPTIONAL_LAYERS: dict[str, tuple[str, ...]] = {
    "lane_groups_polygons": (),
    "lane_group_connectors": ("from_lane_group_fid", "to_lane_group_fid"),
    "intersections": (),
    "crosswalks": (),
    "walkways": (),
    "carpark_areas": (),
    "stop_polygons": (),
    "drivable_area": (),
    "generic_drivable_areas": (),
}


@dataclass
class NuPlanLayers:
    """The layers of one nuPlan map, geometry in ``crs`` (the ``meta`` layer's projected CRS, metres).
    ``layers[name]`` is a :class:`~geovla_plugin_nuplan.gpkg.Layer`; optional layers absent from the file
    are empty. ``location`` / ``version`` come from the ``<location>/<version>/map.gpkg`` path."""

    path: Path
    crs: str
    layers: dict[str, Layer]
    location: str
    version: str

    def layer(self, name: str) -> Layer:
        try:
            return self.layers[name]
        except KeyError:
            raise MapError(f"{self.path}: no layer {name!r}") from None


def _meta(gpkg: GeoPackage) -> dict[str, str]:
    meta = gpkg.layer("meta")
    return {str(k): str(v) for k, v in zip(meta.column("key"), meta.column("value"))}


def _target_crs(path: Path, value: str | None):
    import pyproj

    if not value:
        raise MapError(f"{path}: layer 'meta' has no 'projectedCoordSystem' row (nuPlan maps name their CRS there)")
    try:
        crs = pyproj.CRS.from_user_input(value)
    except pyproj.exceptions.CRSError:
        raise MapError(f"{path}: layer 'meta': projectedCoordSystem {value!r} is not a known CRS") from None
    if not crs.is_projected:
        raise MapError(f"{path}: layer 'meta': projectedCoordSystem {value!r} is not a projected CRS in metres "
                       f"({crs.name})")
    return crs


def _layer_crs(gpkg: GeoPackage, layer: Layer):
    import pyproj

    where = f"{gpkg.path}, layer {layer.name!r}"
    entry = gpkg.srs.get(layer.srs_id) if layer.srs_id is not None else None
    if entry is None or layer.srs_id in (0, -1):
        raise MapError(f"{where}: geometry has an undefined CRS (srs_id {layer.srs_id}); cannot place it in the map's CRS")
    org, code, definition = entry
    if definition.strip().lower() in ("", "undefined") or definition.lstrip().upper().startswith(("LOCAL_CS", "ENGCRS", "ENGINEERING")):
        raise MapError(f"{where}: geometry has an undefined CRS ({org}:{code}, srs_id {layer.srs_id}); "
                       "cannot place it in the map's CRS")
    try:
        if org.upper() == "EPSG" and code > 0:
            return pyproj.CRS.from_epsg(code)
        return pyproj.CRS.from_wkt(definition)
    except pyproj.exceptions.CRSError:
        raise MapError(f"{where}: unknown CRS {org}:{code} (srs_id {layer.srs_id})") from None


def _reproject(layer: Layer, transformer) -> None:
    geoms = layer.geometry
    ok = np.array([g is not None for g in geoms], dtype=bool)
    if ok.any():
        def fn(xy: np.ndarray) -> np.ndarray:
            x, y = transformer.transform(xy[:, 0], xy[:, 1])
            return np.column_stack([x, y])

        geoms[ok] = shapely.transform(geoms[ok], fn)


def read_nuplan_layers(path: str | Path) -> NuPlanLayers:
    """Read a nuPlan ``map.gpkg``: check the schema (every required layer and column, else a
    :class:`MapError` naming the file, layer and column), read the CRS from ``meta`` and bring every
    layer into it."""
    import pyproj

    path = Path(path)
    wanted = list(REQUIRED_LAYERS) + list(OPTIONAL_LAYERS)
    gpkg = read_geopackage(path, wanted)
    for name, cols in REQUIRED_LAYERS.items():
        if name not in gpkg.layers:
            raise MapError(f"{path}: missing layer {name!r} (a nuPlan map has {', '.join(REQUIRED_LAYERS)})")
    for name, cols in {**REQUIRED_LAYERS, **OPTIONAL_LAYERS}.items():
        layer = gpkg.layers.get(name)
        if layer is None:
            continue
        for c in cols:
            if c not in layer.columns:
                raise MapError(f"{path}, layer {name!r}: missing column {c!r}")
        if name != "meta" and layer.geometry is None:
            raise MapError(f"{path}, layer {name!r}: has no geometry column")
    meta = _meta(gpkg)
    target = _target_crs(path, meta.get("projectedCoordSystem"))
    for name, layer in gpkg.layers.items():
        if layer.geometry is None or not len(layer):
            continue
        src = _layer_crs(gpkg, layer)
        if src != target:
            try:
                transformer = pyproj.Transformer.from_crs(src, target, always_xy=True)
            except pyproj.exceptions.ProjError as exc:
                raise MapError(f"{path}, layer {name!r}: cannot transform {src.name} to {target.name} ({exc})") from None
            _reproject(layer, transformer)
    layers = dict(gpkg.layers)
    for name in OPTIONAL_LAYERS:
        if name not in layers:
            layers[name] = Layer(name, np.zeros(0, np.int64), np.empty(0, object),
                                 {c: np.empty(0, object) for c in OPTIONAL_LAYERS[name]})
    p = path.resolve()
    in_root = (p.parent.parent.parent / MAPS_INDEX).is_file()  # <root>/<location>/<version>/map.gpkg
    location = p.parent.parent.name if in_root else (p.stem if p.stem != "map" else p.parent.name)
    return NuPlanLayers(path, meta["projectedCoordSystem"], layers, location=location,
                        version=p.parent.name if in_root else "")


def map_locations(maps_root: str | Path) -> dict[str, str]:
    """``{location: version}`` from ``<maps_root>/nuplan-maps-v1.0.json``."""
    root = Path(maps_root)
    index = root / MAPS_INDEX
    if not index.is_file():
        raise MapError(f"{root}: not a nuPlan maps root (no {MAPS_INDEX})")
    try:
        data = json.loads(index.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise MapError(f"{index}: line {exc.lineno}: invalid JSON ({exc.msg})") from None
    if not isinstance(data, dict):
        raise MapError(f"{index}: expected an object of location -> {{\"version\": ...}}")
    out = {}
    for loc, entry in data.items():
        if not isinstance(entry, dict) or not isinstance(entry.get("version"), str):
            raise MapError(f"{index}: location {loc!r} has no 'version' string")
        out[str(loc)] = entry["version"]
    return out


def find_map_file(maps_root: str | Path, location: str) -> Path:
    """``<maps_root>/<location>/<version>/map.gpkg`` with the version from the maps index; a clear
    :class:`MapError` when the location is not indexed or its file is missing."""
    versions = map_locations(maps_root)
    if location not in versions:
        raise MapError(f"{Path(maps_root) / MAPS_INDEX}: unknown map location {location!r} "
                       f"(known: {', '.join(sorted(versions)) or 'none'})")
    path = Path(maps_root) / location / versions[location] / "map.gpkg"
    if not path.is_file():
        raise MapError(f"{path}: map file of location {location!r} (version {versions[location]}) is missing")
    return path
