"""Scoring proposals of one scene: simulate, compute every sub-metric, aggregate as ``PDMScorer`` does.

:class:`PreparedScene` holds the agent-independent work for a scene (drivable map, observation trees,
centreline, the reference proposal's metrics); :func:`evaluate_proposals` scores a batch of proposals,
vectorised over proposals and time; :func:`aggregate` turns metrics into PDM scores, normalising progress
by the best proposal in the batch (quirk 5).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely

from . import constants as C
from .drivable import DrivableMap, ego_areas_of_maps
from .ego_box import closed_rings, ego_coords
from .metrics import (
    comfort_terms,
    drivable_area_compliance,
    driving_direction_compliance,
    no_at_fault_collisions,
    raw_progress,
    time_to_collision,
)
from .metrics.ttc import projected_rings
from .observation import Observation
from .scene import ScoringScene
from .simulation import simulate
from .trajectory import initial_state_arrays


@dataclass
class ProposalMetrics:
    """Every per-proposal quantity NAVSIM computes, for ``B`` proposals."""

    states: np.ndarray  # (B, 41, 11) simulated
    nc: np.ndarray
    dac: np.ndarray
    ddc: np.ndarray
    ttc: np.ndarray
    comfort: np.ndarray
    comfort_terms: np.ndarray  # (B, 6)
    progress_raw: np.ndarray
    collision_step: np.ndarray  # first at-fault collision step, inf if none
    ttc_step: np.ndarray
    ego_areas: np.ndarray  # (B, 41, 3)
    contacts: list[list[dict]] = field(default_factory=list)

    @property
    def multiplier(self) -> np.ndarray:
        return self.nc * self.dac

    def take(self, idx: np.ndarray | list[int]) -> ProposalMetrics:
        idx = np.asarray(idx)
        return ProposalMetrics(
            self.states[idx], self.nc[idx], self.dac[idx], self.ddc[idx], self.ttc[idx], self.comfort[idx],
            self.comfort_terms[idx], self.progress_raw[idx], self.collision_step[idx], self.ttc_step[idx],
            self.ego_areas[idx], [self.contacts[i] for i in idx.tolist()],
        )


@dataclass
class PreparedScene:
    scene: ScoringScene
    initial_state: np.ndarray
    drivable: DrivableMap
    observation: Observation
    centerline: shapely.LineString
    reference: ProposalMetrics | None = None  # the reference proposal (PDM-Closed stand-in), scored once

    @classmethod
    def build(cls, scene: ScoringScene) -> PreparedScene:
        return cls.build_many([scene])[0]

    @classmethod
    def build_many(cls, scenes: list[ScoringScene]) -> list[PreparedScene]:
        """:meth:`build` for many scenes, each step one numpy / shapely call over all of them."""
        if not scenes:
            return []
        inits = initial_state_arrays([s.ego for s in scenes])
        ego = np.array([(s.ego.x, s.ego.y, s.ego.heading) for s in scenes], dtype=np.float64)
        centers = np.stack([ego[:, 0] + C.REAR_AXLE_TO_CENTER * np.cos(ego[:, 2]),
                            ego[:, 1] + C.REAR_AXLE_TO_CENTER * np.sin(ego[:, 2])], axis=1)
        maps = DrivableMap.build_many([s.polygons for s in scenes], centers, [s.route_lane_ids for s in scenes])
        observations = Observation.from_tracks_many([s.tracks for s in scenes])
        lines = shapely.linestrings(np.concatenate([s.centerline[:, :2] for s in scenes]),
                                    indices=np.repeat(np.arange(len(scenes)), [len(s.centerline) for s in scenes]))
        return [cls(scene=s, initial_state=i, drivable=m, observation=o, centerline=c)
                for s, i, m, o, c in zip(scenes, inits, maps, observations, lines)]


def evaluate_proposals(prepared: PreparedScene, proposal_states: np.ndarray) -> ProposalMetrics:
    """Simulate ``(B, 41, >=3)`` proposal states and compute all sub-metrics (EP still raw)."""
    states = simulate(proposal_states, prepared.initial_state)
    return metrics_of_states(prepared, states)


def metrics_of_states(prepared: PreparedScene, states: np.ndarray) -> ProposalMetrics:
    """All sub-metrics of already simulated ``(B, 41, 11)`` states."""
    return metrics_of_scenes([prepared], [states])[0]


def metrics_of_scenes(prepared: list[PreparedScene], states: list[np.ndarray]) -> list[ProposalMetrics]:
    """:func:`metrics_of_states` for many scenes at once (``states[i]`` on ``prepared[i]``).

    Everything that does not depend on the scene's map or objects (boxes, comfort, progress, the ego-area
    reductions, DAC, DDC) runs as one numpy / shapely call over all proposals of all scenes; the
    point-in-polygon tests of all scenes run as one batch; collisions and TTC query the scenes' objects
    merged into one observation, each proposal meeting only its own scene's objects (hits are then
    classified per proposal in time order, as NAVSIM does).
    """
    if not prepared:
        return []
    sizes = [len(s) for s in states]
    split = np.cumsum(sizes)[:-1]
    all_states = np.concatenate(states)
    coords = ego_coords(all_states)
    rings = closed_rings(coords)
    coords_l = np.split(coords, split)
    areas_l, inter_l = ego_areas_of_maps([p.drivable for p in prepared], coords_l,
                                         np.split(all_states[..., :2], split))
    areas = np.concatenate(areas_l)
    terms = comfort_terms(all_states)
    lines = np.empty(len(prepared), dtype=object)
    lines[:] = [p.centerline for p in prepared]
    lines = np.repeat(lines, sizes)
    progress = raw_progress(coords, lines)
    dac = drivable_area_compliance(areas)
    ddc = driving_direction_compliance(coords, areas)
    ttc_rings, ttc_centers = projected_rings(all_states, coords)
    # collisions and TTC of all scenes in one query each, on the scenes' observations merged
    observation = merge_observations([p.observation for p in prepared])
    groups = np.repeat(np.arange(len(prepared)), sizes)
    nc = no_at_fault_collisions(all_states, coords, rings, areas, observation, groups=groups)
    ttc = time_to_collision(all_states, coords, areas, np.concatenate(inter_l), observation,
                            projected=(ttc_rings, ttc_centers), groups=groups)
    out, lo = [], 0
    for st, ar in zip(states, areas_l):
        sl = slice(lo, lo + len(st))
        lo += len(st)
        out.append(ProposalMetrics(
            states=st, nc=nc.scores[sl], dac=dac[sl], ddc=ddc[sl], ttc=ttc.scores[sl],
            comfort=terms[sl].all(axis=-1).astype(np.float64), comfort_terms=terms[sl],
            progress_raw=progress[sl], collision_step=nc.first_at_fault_step[sl], ttc_step=ttc.first_step[sl],
            ego_areas=ar, contacts=nc.contacts[sl],
        ))
    return out


def merge_observations(observations: list[Observation]) -> Observation:
    """One :class:`Observation` of many scenes' (queried with each proposal's scene as its group)."""
    return Observation.merge(observations)


@dataclass
class Aggregate:
    ep: np.ndarray
    weighted: np.ndarray  # (B,) weighted average of EP, TTC, C, DDC
    score: np.ndarray  # (B,) PDMS


def aggregate(m: ProposalMetrics) -> Aggregate:
    """``PDMScorer._aggregate_scores`` over the proposals of ``m`` (scored together)."""
    return aggregate_arrays(m.nc, m.dac, m.progress_raw, m.ttc, m.comfort, m.ddc)


def aggregate_arrays(nc: np.ndarray, dac: np.ndarray, progress_raw: np.ndarray, ttc: np.ndarray,
                     comfort: np.ndarray, ddc: np.ndarray) -> Aggregate:
    """:func:`aggregate` of metrics of shape ``(..., B)``: each row's ``B`` proposals scored together (e.g.
    ``(scenes, 2)``: every scene's reference and agent proposal in one call), with the same float operations."""
    multi = nc * dac
    progress = progress_raw * multi
    best = np.max(progress, axis=-1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):  # rows at or below the threshold take the other branch
        ep = np.where(best > C.PROGRESS_DISTANCE_THRESHOLD, progress / best, np.where(multi == 0.0, 0.0, 1.0))
    weights = np.array([C.PROGRESS_WEIGHT, C.TTC_WEIGHT, C.COMFORT_WEIGHT, C.DRIVING_DIRECTION_WEIGHT])
    stacked = np.stack([ep, ttc, comfort, ddc])
    weighted = (stacked * weights.reshape((4,) + (1,) * (stacked.ndim - 1))).sum(axis=0) / weights.sum()
    return Aggregate(ep=ep, weighted=weighted, score=multi * weighted)
