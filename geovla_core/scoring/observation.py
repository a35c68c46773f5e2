"""Logged objects over the 51 observation frames, in one STRtree for all frames.

Mirrors ``PDMObservation.update_detections_tracks``: each frame holds the objects observed then; an
object's type, velocity and heading are those of its FIRST appearance (quirk 2), its position is the
current frame's polygon (whose shapely centroid NAVSIM uses).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely

from .constants import AGENT_TYPES, NUM_OBSERVATION_FRAMES
from .ego_box import CENTER, box_coords, polygons, ring_polygons, separating_axis_test
from .scene import Track


@dataclass
class Observation:
    tokens: list[str]  # per track
    is_agent: np.ndarray  # (n_tracks,) bool: vehicle / pedestrian / bicycle
    first_speed: np.ndarray  # (n_tracks,) speed at first appearance (0 for static types)
    first_heading: np.ndarray  # (n_tracks,) heading at first appearance
    entry_track: np.ndarray  # (n_entries,) track index of each (frame, track) polygon
    entry_frame: np.ndarray  # (n_entries,) frame index
    entry_coords: np.ndarray  # (n_entries, 5, 2) box corners (FL, RL, RR, FR) and centre
    entry_radius: np.ndarray  # (n_entries,) half diagonal of each box
    frame_entries: np.ndarray  # (n_tracks, n_frames) entry index, -1 where absent
    # shapely polygons and their GEOS centroids (what NAVSIM uses), made on first use, entry by entry
    _polygons: np.ndarray = field(default=None, repr=False)
    _centroids: np.ndarray = field(default=None, repr=False)

    def __post_init__(self) -> None:
        n = len(self.entry_track)
        if self._polygons is None:
            self._polygons = np.full(n, None, dtype=object)
        if self._centroids is None:
            self._centroids = np.full((n, 2), np.nan)

    @property
    def entry_centers(self) -> np.ndarray:
        """``(n_entries, 2)`` box centres (the logged positions; within rounding of the centroids)."""
        return self.entry_coords[:, CENTER]

    def polygons_of(self, idx: np.ndarray) -> np.ndarray:
        """The shapely polygons of entries ``idx`` (made now for those not made yet)."""
        idx = np.asarray(idx, dtype=np.int64)
        missing = np.unique(idx[self._polygons[idx] == None])  # noqa: E711 - elementwise on an object array
        if len(missing):
            self._polygons[missing] = polygons(self.entry_coords[missing])
        return self._polygons[idx]

    def centroids_of(self, idx: np.ndarray) -> np.ndarray:
        """``(len(idx), 2)`` GEOS centroids of the polygons of entries ``idx``."""
        idx = np.asarray(idx, dtype=np.int64)
        missing = np.unique(idx[np.isnan(self._centroids[idx, 0])])
        if len(missing):
            self._centroids[missing] = shapely.get_coordinates(shapely.centroid(self.polygons_of(missing)))
        return self._centroids[idx]

    @property
    def entry_polygons(self) -> np.ndarray:
        """``(n_entries,)`` shapely polygons of every entry."""
        return self.polygons_of(np.arange(len(self.entry_track)))

    @property
    def entry_centroids(self) -> np.ndarray:
        """``(n_entries, 2)`` GEOS centroids of every entry's polygon."""
        return self.centroids_of(np.arange(len(self.entry_track)))

    @classmethod
    def from_tracks(cls, tracks: tuple[Track, ...] | list[Track]) -> Observation:
        if len(tracks) == 0:
            return cls._empty()
        return cls.from_tracks_many([tracks])[0]

    @classmethod
    def from_tracks_many(cls, scenes_tracks: list[tuple[Track, ...] | list[Track]]) -> list[Observation]:
        """:meth:`from_tracks` for many scenes, with one numpy / shapely call per step for all of them."""
        tracks = [t for ts in scenes_tracks for t in ts]
        if not tracks:
            return [cls._empty() for _ in scenes_tracks]
        whole = cls._build(tracks)
        out, t0, e0 = [], 0, 0
        for ts in scenes_tracks:
            n = len(ts)
            if n == 0:
                out.append(cls._empty())
                continue
            e1 = int(np.searchsorted(whole.entry_track, t0 + n))
            fe = whole.frame_entries[t0:t0 + n]
            out.append(cls(whole.tokens[t0:t0 + n], whole.is_agent[t0:t0 + n], whole.first_speed[t0:t0 + n],
                           whole.first_heading[t0:t0 + n], whole.entry_track[e0:e1] - t0, whole.entry_frame[e0:e1],
                           whole.entry_coords[e0:e1], whole.entry_radius[e0:e1], np.where(fe >= 0, fe - e0, -1)))
            t0, e0 = t0 + n, e1
        return out

    @classmethod
    def _empty(cls) -> Observation:
        return cls([], np.zeros(0, dtype=bool), np.zeros(0), np.zeros(0), np.empty(0, dtype=np.int64),
                   np.empty(0, dtype=np.int64), np.empty((0, 5, 2)), np.empty(0),
                   np.full((0, NUM_OBSERVATION_FRAMES), -1, dtype=np.int64))

    @classmethod
    def _build(cls, tracks: list[Track]) -> Observation:
        n = len(tracks)
        states = np.stack([t.states for t in tracks])  # (n, 51, 5)
        seen = np.isfinite(states).all(axis=2)
        first = states[np.arange(n), np.argmax(seen, axis=1)]
        is_agent = np.isin(np.array([t.type for t in tracks]), list(AGENT_TYPES))
        half = np.array([(t.length / 2.0, t.width / 2.0) for t in tracks])
        et, ef = np.nonzero(seen)  # track-major, frames ascending
        if any(t.sizes is not None for t in tracks):  # boxes whose size changes over the frames
            half_f = np.repeat(half[:, None, :], NUM_OBSERVATION_FRAMES, axis=1)
            for i, t in enumerate(tracks):
                if t.sizes is not None:
                    half_f[i] = t.sizes / 2.0
            half_e = half_f[et, ef]
        else:
            half_e = half[et]
        coords = box_coords(states[et, ef, :2], states[et, ef, 2], half_e[:, 0], half_e[:, 1])
        # the metric cache stores non-agent types as static objects: zero velocity
        speed = np.where(is_agent, np.hypot(first[:, 3], first[:, 4]), 0.0)
        frame_entries = np.full((n, NUM_OBSERVATION_FRAMES), -1, dtype=np.int64)
        frame_entries[et, ef] = np.arange(len(et))
        return cls([t.token for t in tracks], is_agent, speed, first[:, 2].copy(), et, ef, coords,
                   np.hypot(half_e[:, 0], half_e[:, 1]), frame_entries)

    @classmethod
    def merge(cls, observations: list[Observation]) -> Observation:
        """The observations of many scenes as one, tracks and entries renumbered scene after scene;
        ``group_offsets`` says which tracks belong to which scene, so a query with ``groups`` (the scene of
        each input) only meets that scene's objects."""
        n_tracks = np.array([len(o.tokens) for o in observations], dtype=np.int64)
        n_entries = np.array([len(o.entry_track) for o in observations], dtype=np.int64)
        t_off = np.concatenate([[0], np.cumsum(n_tracks)])
        e_off = np.concatenate([[0], np.cumsum(n_entries)])
        cat = lambda name: np.concatenate([getattr(o, name) for o in observations]) if observations else None
        frames = [np.where(o.frame_entries >= 0, o.frame_entries + off, -1) for o, off in zip(observations, e_off)]
        merged = cls(
            [t for o in observations for t in o.tokens], cat("is_agent"), cat("first_speed"), cat("first_heading"),
            np.concatenate([o.entry_track + off for o, off in zip(observations, t_off)]), cat("entry_frame"),
            cat("entry_coords"), cat("entry_radius"), np.concatenate(frames), cat("_polygons"), cat("_centroids"))
        merged.group_offsets = t_off
        return merged

    group_offsets = None  # set by merge(): tracks of group g are group_offsets[g] .. group_offsets[g + 1] - 1

    def query_same_frame(self, geoms: np.ndarray, centers: np.ndarray, radius: float,
                         frames: np.ndarray, groups: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Pairs ``(input index, entry index)`` where ``geoms[i]`` (a box of centre ``centers[i]`` and
        half diagonal ``radius``) intersects an object polygon observed in frame ``frames[i]``. ``geoms`` are
        shapely polygons or ``(n, 5, 2)`` closed rings; rings become polygons only for the candidates.
        ``groups`` (on an observation from :meth:`merge`): the scene of each input, whose objects alone it meets.

        A bounding-circle test in numpy picks the candidates; the exact test is GEOS ``intersects`` with
        the ego polygon prepared, the predicate NAVSIM's ``STRtree.query(..., predicate="intersects")``
        evaluates (for rings, only where a separating-axis test in numpy cannot tell it for sure).
        """
        empty = np.empty(0, dtype=np.int64)
        if len(self.entry_track) == 0 or len(geoms) == 0:
            return empty, empty
        c = self.entry_centers
        if groups is None:
            ent = self.frame_entries[:, frames]  # (n_tracks, n_inputs)
            present = ent >= 0
            safe = np.where(present, ent, 0)
            d = np.hypot(c[safe, 0] - centers[None, :, 0], c[safe, 1] - centers[None, :, 1])
            near = present & (d <= self.entry_radius[safe] + radius + 1e-6)
            track_i, inp = np.nonzero(near)
            ent = ent[track_i, inp]
        else:  # (input, track of the input's scene) pairs, then the same tests
            lo = self.group_offsets[groups]
            count = self.group_offsets[groups + 1] - lo
            inp = np.repeat(np.arange(len(groups)), count)
            start = np.cumsum(count) - count
            track = lo[inp] + (np.arange(len(inp)) - start[inp])
            ent = self.frame_entries[track, frames[inp]]
            keep = ent >= 0
            inp, ent = inp[keep], ent[keep]
            d = np.hypot(c[ent, 0] - centers[inp, 0], c[ent, 1] - centers[inp, 1])
            near = d <= self.entry_radius[ent] + radius + 1e-6
            inp, ent = inp[near], ent[near]
        if len(inp) == 0:
            return empty, empty
        rings = geoms.dtype != object  # closed ego rings, not GEOS polygons
        hit = self._rings_intersect(geoms[inp], ent) if rings else self._geos_intersects(geoms[inp], ent)
        order = np.lexsort((ent[hit], inp[hit]))
        return inp[hit][order], ent[hit][order]

    def _rings_intersect(self, rings: np.ndarray, entries: np.ndarray) -> np.ndarray:
        """GEOS ``intersects`` of each closed ego ring ``rings[i]`` with the polygon of entry ``entries[i]``;
        GEOS polygons are made only for the pairs the separating-axis test leaves undecided."""
        hit, decided = separating_axis_test(rings[:, :4], self.entry_coords[entries, :4])
        todo = np.flatnonzero(~decided)
        if len(todo):
            hit[todo] = self._geos_intersects(ring_polygons(rings[todo]), entries[todo])
        return hit

    def _geos_intersects(self, polygons: np.ndarray, entries: np.ndarray) -> np.ndarray:
        """GEOS ``intersects`` of each ego polygon ``polygons[i]`` (prepared here) with entry ``entries[i]``'s."""
        shapely.prepare(polygons)
        return shapely.intersects(polygons, self.polygons_of(entries))
