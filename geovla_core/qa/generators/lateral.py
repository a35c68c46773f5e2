"""Lateral-constraint categories: ``lane`` (lane count, ego-lane index, line types, lane changes) and
``boundary`` (distances to the road boundaries, lane width, curb or shoulder, off-road risk)."""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely

from ...maps.model import LineType
from ...maps.queries import boundary_distances, lane_position, lateral_chain
from ..records import QAPair
from ..scene import QAScene
from .base import QAGenerator, count_words, ego_match, fmt_m, ordinal, pick, sentence

__all__ = ["LaneQA", "BoundaryQA", "LINE_WORDS", "EGO_HALF_WIDTH"]

EGO_HALF_WIDTH = 2.297 / 2.0
"""Half the ego's width (NAVSIM's Pacifica), for the off-road margin."""

#: line type -> (truth label, words in an answer)
LINE_WORDS: dict[LineType, tuple[str, str]] = {
    LineType.DASHED: ("dashed", "a dashed line"),
    LineType.SOLID: ("solid", "a solid line"),
    LineType.CURB: ("curb", "a curb"),
    LineType.ROAD_BORDER: ("road_border", "the road border"),
    LineType.VIRTUAL: ("unmarked", "an unmarked boundary"),
}


def _lane_change(scene: QAScene, lane_id: str, side: str, line: LineType) -> tuple[str, str]:
    """``(truth label, reason)`` for a lane change towards ``side``."""
    lane = scene.road_map.lanes[lane_id]
    nb = lane.left_neighbor if side == "left" else lane.right_neighbor
    same = lane.left_same_direction if side == "left" else lane.right_same_direction
    if nb is None or not scene.road_map.lanes[nb].drivable:
        return "not_allowed", f"there is no drivable lane to the {side}"
    if not same:
        return "not_allowed", f"the lane to the {side} carries oncoming traffic"
    if line == LineType.UNKNOWN:
        return "not_allowed", f"the type of the {side} line is not mapped, so a lane change cannot be confirmed"
    if not line.crossable:
        word = LINE_WORDS[line][1]
        return "not_allowed", f"the ego lane is bounded by {word} on the {side}"
    word = "dashed line" if line == LineType.DASHED else "unmarked boundary"
    return "allowed", f"across the {word} into a lane going the same way"


class LaneQA(QAGenerator):
    category = "lane"
    description = "lane count, ego-lane index, lane-line types and lane-change constraints"

    def facts(self, scene: QAScene) -> dict[str, Any] | None:
        match = ego_match(scene)
        if match is None:
            return None
        pos = lane_position(scene.road_map, match.lane_id)
        lane = scene.road_map.lanes[match.lane_id]
        lt, rt = lane.left.line_type, lane.right.line_type
        return {
            "lane_count": pos.lane_count, "from_left": pos.index_from_left, "from_right": pos.index_from_right,
            "left_line": lt, "right_line": rt,
            "change_left": _lane_change(scene, lane.id, "left", lt),
            "change_right": _lane_change(scene, lane.id, "right", rt),
        }

    @property
    def variants(self):
        return (self._count_index, self._line_types, self._lane_changes)

    def _count_index(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = pick(rng, (
            "How many lanes are present, and which lane contains the ego vehicle?",
            "How many lanes run in the ego vehicle's direction of travel, and which one is it driving in?",
            "Which lane is the ego vehicle in, and how many lanes are there in its direction?",
        ))
        n = f["lane_count"]
        if n == 1:
            a = "There is one lane in the ego vehicle's direction of travel, and the ego vehicle is in that only lane."
            return QAPair(q, a, {"lane_count": 1, "ego_lane_from_left": 1})
        side = "left" if rng.random() < 0.5 else "right"
        k = f["from_left"] if side == "left" else f["from_right"]
        other = "right" if side == "left" else "left"
        extra = f" (the {side}most lane)" if k == 1 else f" (the {other}most lane)" if k == n else ""
        a = (f"There are {count_words(n, 'lane')} in the ego vehicle's direction of travel; "
             f"the ego vehicle is in the {ordinal(k)} lane from the {side}{extra}.")
        return QAPair(q, a, {"lane_count": n, f"ego_lane_from_{side}": k})

    def _line_types(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair | None:
        if f["left_line"] not in LINE_WORDS or f["right_line"] not in LINE_WORDS:
            return None
        q = pick(rng, (
            "What types of lane lines bound the ego lane?",
            "What kind of markings are on the left and right of the ego lane?",
            "Which line types delimit the lane the ego vehicle is driving in?",
        ))
        (lt, lw), (rt, rw) = LINE_WORDS[f["left_line"]], LINE_WORDS[f["right_line"]]
        a = f"The ego lane is bounded by {lw} on the left and {rw} on the right."
        return QAPair(q, a, {"left_line": lt, "right_line": rt})

    def _lane_changes(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = pick(rng, (
            "Can the ego vehicle change lanes to the left or to the right?",
            "Which lateral lane changes are permitted from the ego lane?",
            "Is a lane change possible on either side of the ego vehicle?",
        ))
        parts = []
        for side in ("left", "right"):
            label, reason = f[f"change_{side}"]
            if label == "allowed":
                parts.append(f"a lane change to the {side} is allowed {reason}")
            else:
                parts.append(f"a lane change to the {side} is not possible because {reason}")
        a = sentence("; ".join(parts))
        return QAPair(q, a, {"lane_change_left": f["change_left"][0], "lane_change_right": f["change_right"][0]})


SHOULDER_TYPES = ("shoulder", "stop", "emergency", "emergency_lane", "hard_shoulder")
"""Lane types that count as a shoulder (OpenDRIVE ``stop`` is the hard shoulder)."""


def _right_edge(scene: QAScene, lane_id: str) -> str:
    """What bounds the road on the ego's right: a shoulder lane beside the outermost drivable lane, a
    curb line, or else an unmarked road border. The shoulder may be a non-drivable lane the map does
    not link as a neighbour, so lanes touching the outer bound beside the ego are looked up too."""
    rmap = scene.road_map
    cur, side = rmap.lanes[lane_id], "right"
    chain = lateral_chain(rmap, lane_id, "right", same_direction_only=False, drivable_only=False)
    for nb_id, own_side in chain:
        nb = rmap.lanes[nb_id]
        if not nb.drivable:
            if nb.lane_type in SHOULDER_TYPES:
                return "shoulder"
            break
        cur, side = nb, own_side
    bound = cur.right if side == "right" else cur.left
    foot = shapely.line_interpolate_point(bound.linestring, shapely.line_locate_point(
        bound.linestring, shapely.points(np.asarray(scene.pose[:2]))))
    for other in rmap.lanes_near(shapely.get_coordinates(foot)[0], 0.3):
        lane = rmap.lanes[other]
        if other != cur.id and not lane.drivable and lane.lane_type in SHOULDER_TYPES:
            return "shoulder"
    return "curb" if bound.line_type == LineType.CURB else "road_border"


_EDGE_WORDS = {"curb": "a curb", "shoulder": "a shoulder", "road_border": "an unmarked road edge"}


class BoundaryQA(QAGenerator):
    category = "boundary"
    description = "distances to the left and right road boundaries, lane width, curb or shoulder, off-road risk"

    def facts(self, scene: QAScene) -> dict[str, Any] | None:
        match = ego_match(scene)
        if match is None:
            return None
        d = boundary_distances(scene.road_map, scene.pose, match)
        if d is None or not np.isfinite([d.to_left_road_edge, d.to_right_road_edge, d.lane_width]).all():
            return None
        margin = min(d.to_left_road_edge, d.to_right_road_edge) - EGO_HALF_WIDTH
        risk = "high" if margin < 0.5 else "moderate" if margin < 1.5 else "low"
        return {"left": d.to_left_road_edge, "right": d.to_right_road_edge, "width": d.lane_width,
                "edge": _right_edge(scene, match.lane_id), "risk": risk, "margin": margin}

    @property
    def variants(self):
        return (self._distances, self._width, self._edge_risk)

    def _distances(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = pick(rng, (
            "Approximately how far is the ego vehicle from the left and right road boundaries?",
            "How much room is there between the ego vehicle and the road edges on either side?",
            "What are the distances from the ego vehicle to the left and right edges of the road?",
        ))
        a = (f"The ego vehicle is about {fmt_m(f['left'], 1)} from the left road boundary and about "
             f"{fmt_m(f['right'], 1)} from the right road boundary.")
        return QAPair(q, a, {"left_boundary_m": round(f["left"], 3), "right_boundary_m": round(f["right"], 3)})

    def _width(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = pick(rng, (
            "How wide is the ego lane?",
            "What is the width of the lane the ego vehicle occupies?",
            "Roughly how wide is the drivable lane the ego vehicle is in?",
        ))
        a = f"The ego lane is about {fmt_m(f['width'], 1)} wide."
        return QAPair(q, a, {"lane_width_m": round(f["width"], 3)})

    def _edge_risk(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = pick(rng, (
            "What bounds the road on the right, and how high is the risk of leaving the road?",
            "Is the right side of the road a curb or a shoulder, and how close is the ego vehicle to leaving the road?",
            "Describe the right road edge and the off-road risk for the ego vehicle.",
        ))
        why = {"high": "the ego vehicle is within half a metre of a road edge",
               "moderate": "the ego vehicle has less than 1.5 m to spare to the nearest road edge",
               "low": "the ego vehicle has ample room to both road edges"}[f["risk"]]
        a = (f"The right edge of the road is {_EDGE_WORDS[f['edge']]} about {fmt_m(f['right'], 1)} to the right; "
             f"the off-road risk is {f['risk']}, as {why}.")
        return QAPair(q, a, {"right_edge": f["edge"], "right_boundary_m": round(f["right"], 3), "offroad_risk": f["risk"]})
