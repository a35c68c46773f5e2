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
# metres: far above the rounding of the projections below (corners taken relative to one corner, so
# ~1e-14), far below any gap or overlap that matters; pairs closer to touching than this go to GEOS
SEPARATION_MARGIN = 1e-6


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


def _rectangle_frames(corners: np.ndarray) -> tuple[np.ndarray, ...]:
    """Centre, unit axes (along, across) and half extents of ``(n, 4, 2)`` FL, RL, RR, FR box corners."""
    center = (corners[:, FRONT_LEFT] + corners[:, REAR_RIGHT]) / 2.0
    along = corners[:, FRONT_LEFT] - corners[:, REAR_LEFT]
    across = corners[:, REAR_LEFT] - corners[:, REAR_RIGHT]
    length, width = np.hypot(along[:, 0], along[:, 1]), np.hypot(across[:, 0], across[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):  # a degenerate box: NaN axes, so undecided below
        return center, along / length[:, None], across / width[:, None], length / 2.0, width / 2.0


def separating_axis_test(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(intersect, decided)`` for the boxes ``a[i]``, ``b[i]`` (``(n, 4, 2)`` FL, RL, RR, FR corners), by
    the separating-axis theorem on the four box axes. Decided where the two are apart along some axis, or
    overlap along every axis, by more than :data:`SEPARATION_MARGIN`: there GEOS ``intersects`` gives the
    same answer; the rest (touching within the margin, degenerate or non-finite boxes) is left to GEOS."""
    origin = a[:, FRONT_LEFT, None]  # relative coordinates: no rounding of large map coordinates below
    ca, ua, va, ha, wa = _rectangle_frames(a - origin)
    cb, ub, vb, hb, wb = _rectangle_frames(b - origin)
    d = cb - ca
    dot = lambda p, q: p[:, 0] * q[:, 0] + p[:, 1] * q[:, 1]  # noqa: E731
    uu, uv, vu, vv = np.abs(dot(ua, ub)), np.abs(dot(ua, vb)), np.abs(dot(va, ub)), np.abs(dot(va, vb))
    # per axis: the two boxes' projected half extents minus the distance of their centres along it
    overlap = np.stack([ha + hb * uu + wb * uv - np.abs(dot(d, ua)), wa + hb * vu + wb * vv - np.abs(dot(d, va)),
                        hb + ha * uu + wa * vu - np.abs(dot(d, ub)), wb + ha * uv + wa * vv - np.abs(dot(d, vb))])
    intersect = (overlap > SEPARATION_MARGIN).all(axis=0)
    return intersect, intersect | (overlap < -SEPARATION_MARGIN).any(axis=0)
