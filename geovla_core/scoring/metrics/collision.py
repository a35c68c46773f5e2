"""NC, no at-fault collisions (0 / 0.5 / 1), as ``PDMScorer._calculate_no_at_fault_collision``.

Candidate (proposal, step, object) hits come from one vectorised STRtree query; only the hits are then
classified, in time order, because an object hit without fault is ignored for the rest of the horizon.
Collision types, in order: stopped ego (speed <= 0.05 m/s, not at fault); stopped track (non-agent, or
first-appearance speed <= 0.05 m/s; at fault); rear (object > 150 deg off the ego heading, not at fault);
front (the FL-FR edge touches the object; at fault); lateral (at fault only in multiple lanes or off the
drivable area). An at-fault hit scores 0 for agents, 0.5 for static objects.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely

from ..constants import COLLISION_STOPPED_SPEED_THRESHOLD
from ..drivable import MULTIPLE_LANES, NON_DRIVABLE_AREA
from ..ego_box import CENTER, EGO_RADIUS, FRONT_LEFT, FRONT_RIGHT
from ..observation import Observation
from .relation import _BEHIND, is_behind, relative_angle, relative_angles

STOPPED_EGO, STOPPED_TRACK, REAR, FRONT, LATERAL = "stopped_ego", "stopped_track", "rear", "front", "lateral"


@dataclass
class CollisionResult:
    scores: np.ndarray  # (B,) 0 / 0.5 / 1
    first_at_fault_step: np.ndarray  # (B,) float, inf when none
    contacts: list[list[dict]] = field(default_factory=list)  # per proposal: {step, token, type, at_fault}


def classify(state: np.ndarray, coords: np.ndarray, obs: Observation, entry: int,
             centroid: np.ndarray | None = None) -> str:
    """The collision type of one ego/object contact (``get_collision_type``); ``centroid``: the object
    polygon's centroid when already looked up."""
    if float(np.hypot(state[3], state[4])) <= COLLISION_STOPPED_SPEED_THRESHOLD:
        return STOPPED_EGO
    track = obs.entry_track[entry]
    if not obs.is_agent[track] or obs.first_speed[track] <= COLLISION_STOPPED_SPEED_THRESHOLD:
        return STOPPED_TRACK
    cx, cy = obs.centroids_of([entry])[0] if centroid is None else centroid
    if is_behind(relative_angle(state[0], state[1], state[2], cx, cy)):
        return REAR
    front = shapely.LineString([coords[FRONT_LEFT], coords[FRONT_RIGHT]])
    if shapely.intersects(front, obs.polygons_of([entry])[0]):
        return FRONT
    return LATERAL


def classify_many(states: np.ndarray, coords: np.ndarray, obs: Observation, entries: np.ndarray) -> list[str]:
    """:func:`classify` of many contacts at once (``states[i]``, ``coords[i]`` the ego at contact ``i`` with
    entry ``entries[i]``): the same tests with the same float operations, vectorised."""
    n = len(entries)
    if n == 0:
        return []
    kinds = np.full(n, LATERAL, dtype=object)
    track = obs.entry_track[entries]
    speed = np.hypot(states[:, 3], states[:, 4])
    stopped_ego = speed <= COLLISION_STOPPED_SPEED_THRESHOLD
    stopped_track = ~obs.is_agent[track] | (obs.first_speed[track] <= COLLISION_STOPPED_SPEED_THRESHOLD)
    centroids = obs.centroids_of(entries)
    rear = relative_angles(states[:, 0], states[:, 1], states[:, 2], centroids[:, 0], centroids[:, 1]) > _BEHIND
    open_ = ~(stopped_ego | stopped_track | rear)
    front = np.zeros(n, dtype=bool)
    if open_.any():
        edge = shapely.linestrings(np.stack([coords[open_, FRONT_LEFT], coords[open_, FRONT_RIGHT]], axis=1))
        front[open_] = shapely.intersects(edge, obs.polygons_of(entries[open_]))
    kinds[open_ & front] = FRONT
    kinds[rear] = REAR
    kinds[stopped_track] = STOPPED_TRACK
    kinds[stopped_ego] = STOPPED_EGO
    return kinds.tolist()


def no_at_fault_collisions(states: np.ndarray, coords: np.ndarray, ego_rings: np.ndarray,
                           areas: np.ndarray, obs: Observation, groups: np.ndarray | None = None) -> CollisionResult:
    """``ego_rings``: ``(B, T, 5, 2)`` closed rings of the ego boxes (:func:`..ego_box.closed_rings`);
    ``groups``: the scene of each proposal when ``obs`` merges many scenes (:meth:`Observation.merge`)."""
    b, t = ego_rings.shape[:2]
    scores = np.ones(b)
    first = np.full(b, np.inf)
    contacts: list[list[dict]] = [[] for _ in range(b)]
    steps = np.tile(np.arange(t), b)
    centers = coords[:, :, CENTER].reshape(-1, 2)
    inp, ent = obs.query_same_frame(ego_rings.reshape(-1, 5, 2), centers, EGO_RADIUS, steps,
                                    None if groups is None else np.repeat(groups, t))
    if len(inp) == 0:
        return CollisionResult(scores, first, contacts)
    order = np.lexsort((ent, inp // t, inp % t))  # by step, then proposal
    inp, ent = inp[order], ent[order]
    kinds = classify_many(states.reshape(-1, states.shape[-1])[inp], coords.reshape(-1, *coords.shape[2:])[inp],
                          obs, ent)
    tracks = obs.entry_track[ent]
    ignored: list[set[int]] = [set() for _ in range(b)]
    for i in range(len(inp)):
        p, step, track = int(inp[i] // t), int(inp[i] % t), int(tracks[i])
        if track in ignored[p]:
            continue
        kind = kinds[i]
        in_bad_area = bool(areas[p, step, MULTIPLE_LANES] or areas[p, step, NON_DRIVABLE_AREA])
        at_fault = kind in (FRONT, STOPPED_TRACK) or (kind == LATERAL and in_bad_area)
        contacts[p].append({"step": step, "token": obs.tokens[track], "type": kind, "at_fault": at_fault})
        if at_fault:
            scores[p] = min(scores[p], 0.0 if obs.is_agent[track] else 0.5)
            first[p] = min(first[p], step)
        else:
            ignored[p].add(track)
    return CollisionResult(scores, first, contacts)
