"""TTC, time to collision within bound (0 / 1), as ``PDMScorer._calculate_ttc`` (quirk 6).

At every step the ego box (not rotated) is shifted along its heading by ``speed * dt`` for dt in
{0, 0.3, 0.6, 0.9} s and tested against the objects of frame ``step + dt / 0.1``. A hit is a violation if
the object is ahead (< 30 deg), or if the ego is in multiple lanes, off the drivable area or with its rear
axle inside an intersection and the object is not behind (<= 150 deg); otherwise that object is ignored
from then on. Steps with ego speed < 5e-3 m/s are skipped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..constants import DT, TTC_FUTURE_STEPS, TTC_STOPPED_SPEED_THRESHOLD
from ..drivable import MULTIPLE_LANES, NON_DRIVABLE_AREA
from ..ego_box import CENTER, EGO_RADIUS, closed_rings
from ..observation import Observation
from .relation import _AHEAD, _BEHIND, relative_angles


@dataclass
class TTCResult:
    scores: np.ndarray  # (B,)
    first_step: np.ndarray  # (B,) float, inf when none


def projected_rings(states: np.ndarray, coords: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(B, T, 4, 5, 2)`` closed rings of the ego box shifted by speed * {0, 0.3, 0.6, 0.9} s along the
    heading, and their ``(B, T, 4, 2)`` centres (polygons are made only for candidate hits)."""
    rings = closed_rings(coords)  # (B, T, 5, 2)
    speeds = np.hypot(states[..., 3], states[..., 4])
    dxy = np.stack([np.cos(states[..., 2]) * speeds, np.sin(states[..., 2]) * speeds], axis=-1)
    n = len(TTC_FUTURE_STEPS)
    shifted = np.empty(rings.shape[:2] + (n,) + rings.shape[2:])
    centers = np.empty(coords.shape[:2] + (n, 2))
    center = coords[:, :, CENTER]
    for k, step in enumerate(TTC_FUTURE_STEPS):  # written in place: no repeated copies, the same sums
        shift = dxy * (float(step) * DT)
        np.add(rings, shift[:, :, None], out=shifted[:, :, k])
        np.add(center, shift, out=centers[:, :, k])
    return shifted, centers


def time_to_collision(states: np.ndarray, coords: np.ndarray, areas: np.ndarray, in_intersection: np.ndarray,
                      obs: Observation, projected: tuple[np.ndarray, np.ndarray] | None = None,
                      groups: np.ndarray | None = None) -> TTCResult:
    """``projected``: :func:`projected_rings` of these states when already computed (in a batch);
    ``groups``: the scene of each proposal when ``obs`` merges many scenes (:meth:`Observation.merge`)."""
    b, t = states.shape[:2]
    n_future = len(TTC_FUTURE_STEPS)
    scores = np.ones(b)
    first = np.full(b, np.inf)
    speeds = np.hypot(states[..., 3], states[..., 4])
    rings, centers = projected if projected is not None else projected_rings(states, coords)
    flat_p = np.repeat(np.arange(b), t * n_future)
    flat_t = np.tile(np.repeat(np.arange(t), n_future), b)
    flat_k = np.tile(np.arange(n_future), b * t)
    frames = flat_t + np.asarray(TTC_FUTURE_STEPS)[flat_k]
    inp, ent = obs.query_same_frame(rings.reshape(-1, 5, 2), centers.reshape(-1, 2), EGO_RADIUS, frames,
                                    None if groups is None else np.repeat(groups, t * n_future))
    if len(inp) == 0:
        return TTCResult(scores, first)
    # NAVSIM walks the hits in time order (step, projection, proposal) and ignores an object from its first
    # hit that is no violation on; hits at steps where the ego is (nearly) stopped are skipped without
    # ignoring. So per (proposal, object) only the first hit at a moving step decides: a violation there
    # sets TTC 0 at that step; any later violation of that object is later. Vectorised over all hits.
    order = np.lexsort((ent, flat_p[inp], flat_k[inp], flat_t[inp]))
    inp, ent = inp[order], ent[order]
    p, step = flat_p[inp], flat_t[inp]
    moving = speeds[p, step] >= TTC_STOPPED_SPEED_THRESHOLD
    inp, ent, p, step = inp[moving], ent[moving], p[moving], step[moving]
    if len(inp) == 0:
        return TTCResult(scores, first)
    track = obs.entry_track[ent]
    _, first_hit = np.unique(p * len(obs.tokens) + track, return_index=True)
    p, step, ent = p[first_hit], step[first_hit], ent[first_hit]
    st = states[p, step]
    angle = relative_angles(st[:, 0], st[:, 1], st[:, 2], *obs.centroids_of(ent).T)
    risky = areas[p, step, MULTIPLE_LANES] | areas[p, step, NON_DRIVABLE_AREA] | in_intersection[p, step]
    violation = (angle < _AHEAD) | (risky & ~(angle > _BEHIND))
    scores[p[violation]] = 0.0
    np.minimum.at(first, p[violation], step[violation].astype(np.float64))
    return TTCResult(scores, first)
