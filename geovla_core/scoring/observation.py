"""Logged objects over the 51 observation frames, in one STRtree for all frames.

Mirrors ``PDMObservation.update_detections_tracks``: each frame holds the objects observed then; an
object's type, velocity and heading are those of its FIRST appearance (quirk 2), its position is the
current frame's polygon (whose shapely centroid NAVSIM uses).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from .constants import NUM_OBSERVATION_FRAMES
from .ego_box import box_coords, polygons
from .scene import Track


@dataclass
class Observation:
    tokens: list[str]  # per track
    is_agent: np.ndarray  # (n_tracks,) bool: vehicle / pedestrian / bicycle
    first_speed: np.ndarray  # (n_tracks,) speed at first appearance (0 for static types)
    first_heading: np.ndarray  # (n_tracks,) heading at first appearance
    entry_track: np.ndarray  # (n_entries,) track index of each (frame, track) polygon
    entry_frame: np.ndarray  # (n_entries,) frame index
    entry_polygons: np.ndarray  # (n_entries,) shapely polygons
    entry_centroids: np.ndarray  # (n_entries, 2)
    entry_radius: np.ndarray  # (n_entries,) half diagonal of each box
    frame_entries: np.ndarray  # (n_tracks, n_frames) entry index, -1 where absent

    @classmethod
    def from_tracks(cls, tracks: tuple[Track, ...] | list[Track]) -> Observation:
        n = len(tracks)
        if n == 0:
            return cls([], np.zeros(0, dtype=bool), np.zeros(0), np.zeros(0), np.empty(0, dtype=np.int64),
                       np.empty(0, dtype=np.int64), np.empty(0, dtype=object), np.empty((0, 2)), np.empty(0),
                       np.full((0, NUM_OBSERVATION_FRAMES), -1, dtype=np.int64))
        states = np.stack([t.states for t in tracks])  # (n, 51, 5)
        seen = np.isfinite(states).all(axis=2)
        first = states[np.arange(n), np.argmax(seen, axis=1)]
        is_agent = np.array([t.is_agent for t in tracks], dtype=bool)
        half = np.array([(t.length / 2.0, t.width / 2.0) for t in tracks])
        et, ef = np.nonzero(seen)  # track-major, frames ascending
        half_e = half[et]
        for i, t in enumerate(tracks):  # boxes whose size changes over the frames
            if t.sizes is not None:
                rows = et == i
                half_e[rows] = t.sizes[ef[rows]] / 2.0
        coords = box_coords(states[et, ef, :2], states[et, ef, 2], half_e[:, 0], half_e[:, 1])
        polys = polygons(coords)
        # the metric cache stores non-agent types as static objects: zero velocity
        speed = np.where(is_agent, np.hypot(first[:, 3], first[:, 4]), 0.0)
        frame_entries = np.full((n, NUM_OBSERVATION_FRAMES), -1, dtype=np.int64)
        frame_entries[et, ef] = np.arange(len(et))
        return cls([t.token for t in tracks], is_agent, speed, first[:, 2].copy(), et, ef, polys,
                   shapely.get_coordinates(shapely.centroid(polys)), np.hypot(half_e[:, 0], half_e[:, 1]),
                   frame_entries)

    def query_same_frame(self, geoms: np.ndarray, centers: np.ndarray, radius: float,
                         frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pairs ``(input index, entry index)`` where ``geoms[i]`` (a box of centre ``centers[i]`` and
        half diagonal ``radius``) intersects an object polygon observed in frame ``frames[i]``. ``geoms`` are
        shapely polygons or ``(n, 5, 2)`` closed rings; rings become polygons only for the candidates.

        A bounding-circle test in numpy picks the candidates; the exact test is GEOS ``intersects`` with
        the ego polygon prepared, the predicate NAVSIM's ``STRtree.query(..., predicate="intersects")``
        evaluates.
        """
        empty = np.empty(0, dtype=np.int64)
        if len(self.entry_polygons) == 0 or len(geoms) == 0:
            return empty, empty
        ent = self.frame_entries[:, frames]  # (n_tracks, n_inputs)
        present = ent >= 0
        safe = np.where(present, ent, 0)
        d = np.hypot(self.entry_centroids[safe, 0] - centers[None, :, 0], self.entry_centroids[safe, 1] - centers[None, :, 1])
        near = present & (d <= self.entry_radius[safe] + radius + 1e-6)
        track_i, inp = np.nonzero(near)
        if len(inp) == 0:
            return empty, empty
        ent = ent[track_i, inp]
        cand = geoms[inp] if geoms.dtype == object else shapely.polygons(geoms[inp])
        shapely.prepare(cand)
        hit = shapely.intersects(cand, self.entry_polygons[ent])
        order = np.lexsort((ent[hit], inp[hit]))
        return inp[hit][order], ent[hit][order]
