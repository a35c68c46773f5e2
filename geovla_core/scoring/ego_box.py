"""Ego and object boxes as NAVSIM builds them (corner order FL, RL, RR, FR, then the centre).

Corner arithmetic follows nuplan's ``translate_longitudinally_and_laterally`` term by term, so polygons
match NAVSIM's to the last bit (DAC treats a point exactly on a boundary as outside, so bits matter).
"""

from __future__ import annotations

import numpy as np
import shapely

from .constants import EGO_HALF_LENGTH, EGO_HALF_WIDTH, REAR_AXLE_TO_CENTER

FRONT_LEFT, REAR_LEFT, REAR_RIGHT, FRONT_RIGHT, CENTER = range(5)
_HALF_PI = np.pi / 2.0
EGO_RADIUS = float(np.hypot(EGO_HALF_LENGTH, EGO_HALF_WIDTH))  # half diagonal of the ego box


def translate_lon_lat(centers: np.ndarray, headings: np.ndarray, lon: float | np.ndarray,
                      lat: float | np.ndarray) -> np.ndarray:
    """Move ``(..., 2)`` points by ``lon`` along and ``lat`` across their heading."""
    translation = np.stack(
        [
            (lat * np.cos(headings + _HALF_PI)) + (lon * np.cos(headings)),
            (lat * np.sin(headings + _HALF_PI)) + (lon * np.sin(headings)),
        ],
        axis=-1,
    )
    return centers + translation


def box_coords(centers: np.ndarray, headings: np.ndarray, half_length: float | np.ndarray,
               half_width: float | np.ndarray) -> np.ndarray:
    """``(..., 5, 2)``: FL, RL, RR, FR corners and the centre of boxes around ``centers``."""
    out = np.empty(headings.shape + (5, 2))
    out[..., CENTER, :] = centers
    # translate_lon_lat's terms for the four corners, with the four trigonometric values computed once
    cos_lat, sin_lat = np.cos(headings + _HALF_PI), np.sin(headings + _HALF_PI)
    cos_lon, sin_lon = np.cos(headings), np.sin(headings)
    cx, cy = centers[..., 0], centers[..., 1]
    for corner, lon, lat in ((FRONT_LEFT, half_length, half_width), (REAR_LEFT, -half_length, half_width),
                             (REAR_RIGHT, -half_length, -half_width), (FRONT_RIGHT, half_length, -half_width)):
        out[..., corner, 0] = cx + ((lat * cos_lat) + (lon * cos_lon))
        out[..., corner, 1] = cy + ((lat * sin_lat) + (lon * sin_lon))
    return out


def ego_coords(states: np.ndarray) -> np.ndarray:
    """``(B, T, 5, 2)`` ego box corners and centre from ``(B, T, >=3)`` rear-axle states."""
    headings = states[..., 2]
    shift = np.stack([REAR_AXLE_TO_CENTER * np.cos(headings), REAR_AXLE_TO_CENTER * np.sin(headings)], axis=-1)
    centers = states[..., :2] + shift
    return box_coords(centers, headings, EGO_HALF_LENGTH, EGO_HALF_WIDTH)


def closed_rings(coords: np.ndarray) -> np.ndarray:
    """Replace the centre by the first corner, giving closed 5-point rings (NAVSIM's trick)."""
    ring = coords.copy()
    ring[..., CENTER, :] = ring[..., FRONT_LEFT, :]
    return ring


def polygons(coords: np.ndarray) -> np.ndarray:
    """Shapely polygons (object array of shape ``coords.shape[:-2]``) from box coordinates."""
    return ring_polygons(closed_rings(coords))


def ring_polygons(rings: np.ndarray) -> np.ndarray:
    """Shapely polygons of ``(..., 5, 2)`` closed rings: the same geometries as ``shapely.polygons(rings)``,
    built in one ``from_ragged_array`` call (about half the cost)."""
    flat = np.ascontiguousarray(rings, dtype=np.float64).reshape(-1, 5, 2)
    n = len(flat)
    if n == 0:
        return np.empty(rings.shape[:-2], dtype=object)
    out = shapely.from_ragged_array(shapely.GeometryType.POLYGON, flat.reshape(-1, 2),
                                    (np.arange(0, 5 * n + 1, 5), np.arange(n + 1)))
    return out.reshape(rings.shape[:-2])
