"""The map part of NAVSIM's scorer: which polygons contain the ego's corners and centre.

Mirrors ``PDMDrivableMap`` as PDM-Closed builds it: roadblocks, their lanes, the lane connectors of
roadblock connectors (not the connector polygons themselves), intersections and car parks whose geometry
intersects the 200 m square around the ego centre. Quirk 4: only ROADBLOCK, INTERSECTION and CARPARK_AREA
count as drivable for DAC; a point on a polygon boundary is outside (``contains``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from .constants import DRIVABLE_LAYERS, LANE_LAYERS, MAP_RADIUS
from .ego_box import CENTER
from .scene import MapPolygon

MULTIPLE_LANES, NON_DRIVABLE_AREA, ONCOMING_TRAFFIC = range(3)


@dataclass
class DrivableMap:
    tokens: list[str]
    layers: list[str]
    geometries: np.ndarray
    lane_idx: np.ndarray  # indices of LANE / LANE_CONNECTOR polygons
    drivable_idx: np.ndarray  # indices of polygons counting for DAC
    on_route_idx: np.ndarray  # lanes / lane connectors on the route
    intersection_idx: np.ndarray
    tree: shapely.STRtree

    @classmethod
    def build(cls, polygons: tuple[MapPolygon, ...] | list[MapPolygon], center_xy: tuple[float, float],
              route_lane_ids: tuple[str, ...] | list[str], radius: float = MAP_RADIUS) -> DrivableMap:
        kept = [p for p in polygons if p.layer != "ROADBLOCK_CONNECTOR"]
        geoms = np.array([shapely.Polygon(p.exterior, p.interiors or None) for p in kept], dtype=object)
        if len(geoms):
            cx, cy = center_xy
            patch = shapely.box(cx - radius, cy - radius, cx + radius, cy + radius)
            near = shapely.intersects(geoms, patch)
            kept = [p for p, n in zip(kept, near) if n]
            geoms = geoms[near]
        layers = [p.layer for p in kept]
        tokens = [p.id for p in kept]
        route = set(route_lane_ids)
        lane_idx = np.array([i for i, l in enumerate(layers) if l in LANE_LAYERS], dtype=np.int64)
        return cls(
            tokens=tokens,
            layers=layers,
            geometries=geoms,
            lane_idx=lane_idx,
            drivable_idx=np.array([i for i, l in enumerate(layers) if l in DRIVABLE_LAYERS], dtype=np.int64),
            on_route_idx=np.array([i for i in lane_idx if tokens[i] in route], dtype=np.int64),
            intersection_idx=np.array([i for i, l in enumerate(layers) if l == "INTERSECTION"], dtype=np.int64),
            tree=shapely.STRtree(geoms),
        )

    def __post_init__(self) -> None:
        shapely.prepare(self.geometries)

    def points_in_polygons(self, points: np.ndarray) -> np.ndarray:
        """``(..., n_polygons)`` bool: polygon ``j`` contains point ``...`` (boundary excluded)."""
        flat = points.reshape(-1, 2)
        out = np.zeros((len(flat), len(self.geometries)), dtype=bool)
        if len(flat) and len(self.geometries):
            # candidates: polygons meeting the points' bounding box; then prepared point-in-polygon
            # (shapely.contains_xy is what NAVSIM's shapely.vectorized.contains became in shapely 2)
            lo, hi = flat.min(axis=0), flat.max(axis=0)
            cand = self.tree.query(shapely.box(lo[0], lo[1], hi[0], hi[1]))
            if len(cand):
                out[:, cand] = shapely.contains_xy(self.geometries[cand][None, :], flat[:, 0, None], flat[:, 1, None])
        return out.reshape(points.shape[:-1] + (len(self.geometries),))

    def ego_areas(self, coords: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """From ``(B, T, 5, 2)`` ego coords: ``(B, T, 3)`` flags (multiple lanes, non-drivable area,
        oncoming traffic) and the raw ``(B, T, 5, n_polygons)`` membership."""
        inside = self.points_in_polygons(coords)
        corners, center = inside[..., :4, :], inside[..., CENTER, :]
        areas = np.zeros(coords.shape[:2] + (3,), dtype=bool)
        lanes = corners[..., self.lane_idx]  # (B, T, 4, n_lanes)
        per_lane = lanes.sum(axis=-2)  # corners inside each lane
        # quirk 3: >1 lane polygon holds a corner and none holds all four
        areas[..., MULTIPLE_LANES] = ((per_lane > 0).sum(axis=-1) > 1) & np.all(per_lane != 4, axis=-1)
        areas[..., NON_DRIVABLE_AREA] = corners[..., self.drivable_idx].any(axis=-1).sum(axis=-1) < 4
        areas[..., ONCOMING_TRAFFIC] = center[..., self.on_route_idx].sum(axis=-1) == 0
        return areas, inside

    def in_intersection(self, points: np.ndarray) -> np.ndarray:
        """``(...)`` bool: the point lies strictly inside an INTERSECTION polygon of the map."""
        if len(self.intersection_idx) == 0:
            return np.zeros(points.shape[:-1], dtype=bool)
        return self.points_in_polygons(points)[..., self.intersection_idx].any(axis=-1)
