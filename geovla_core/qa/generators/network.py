"""Lane-graph categories: ``intersection`` (kind, distance, local layout) and ``topology`` (merges,
splits, allowed manoeuvres, downstream connectivity)."""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely
from shapely.geometry import LineString

from ...maps.junctions import allowed_manoeuvres, merges_and_splits_ahead, next_intersection
from ...maps.routing import path_ahead
from ..records import QAPair
from ..scene import QAScene
from .base import QAGenerator, count_words, ego_match, fmt_m, pick, sentence

__all__ = ["IntersectionQA", "TopologyQA", "JUNCTION_RANGE_M", "EVENT_RANGE_M", "CROSSWALK_MARGIN_M"]

JUNCTION_RANGE_M = 150.0
"""Intersections farther along the lane graph than this are not asked about."""
EVENT_RANGE_M = 100.0
"""Merges and splits are reported within this distance ahead."""
CROSSWALK_MARGIN_M = 15.0
"""A crosswalk counts as on the way when the path crosses it before or up to this far into the junction."""

_KIND = {"three-way": "three_way", "four-way": "four_way", "other": "other"}


def _kind_words(kind: str, arms: int) -> str:
    if kind == "three_way":
        return "a three-way intersection"
    if kind == "four_way":
        return "a four-way intersection"
    return f"an irregular junction where {count_words(arms, 'road')} meet"


class IntersectionQA(QAGenerator):
    category = "intersection"
    description = "kind of the next intersection, its distance along the lane graph and its local layout"

    def facts(self, scene: QAScene) -> dict[str, Any] | None:
        match = ego_match(scene)
        if match is None:
            return None
        rmap = scene.road_map
        info = next_intersection(rmap, match.lane_id, match.s, JUNCTION_RANGE_M, prefer=scene.route)
        if info is None:
            return None
        facts: dict[str, Any] = {"kind": _KIND[info.kind], "arms": info.arms, "distance": info.distance,
                                 "inside": info.inside, "crosswalk": None}
        if rmap.crosswalks:  # only a map that models crossings can say there is none
            route = path_ahead(rmap, match.lane_id, match.s, info.distance + CROSSWALK_MARGIN_M, prefer=scene.route)
            line = LineString(route.centerline)
            polys = np.array([c.polygon for c in rmap.crosswalks.values()], dtype=object)
            facts["crosswalk"] = bool(np.any(shapely.intersects(polys, line)))
        return facts

    @property
    def variants(self):
        return (self._kind_distance, self._layout, self._crosswalk)

    def _where(self, f: dict[str, Any]) -> tuple[str, dict[str, Any]]:
        if f["inside"]:
            return "the ego vehicle is already inside it", {"inside_intersection": "yes"}
        return f"it is about {fmt_m(f['distance'])} ahead", {"intersection_distance_m": round(f["distance"], 2)}

    def _kind_distance(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = pick(rng, (
            "What intersection structure lies ahead, and how far away is it?",
            "What kind of junction is the ego vehicle approaching, and at what distance?",
            "Describe the next intersection on the ego vehicle's path and its distance.",
        ))
        where, truth = self._where(f)
        a = sentence(f"The next intersection is {_kind_words(f['kind'], f['arms'])}; {where}")
        return QAPair(q, a, {"intersection_kind": f["kind"], **truth})

    def _layout(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = pick(rng, (
            "How many roads meet at the next intersection?",
            "What is the local layout of the intersection ahead?",
            "How many approach arms does the upcoming junction have?",
        ))
        where, truth = self._where(f)
        a = sentence(f"{count_words(f['arms'], 'arm')} meet at the next intersection, which makes it "
                     f"{_kind_words(f['kind'], f['arms'])}; {where}")
        return QAPair(q, a, {"intersection_arms": f["arms"], "intersection_kind": f["kind"], **truth})

    def _crosswalk(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair | None:
        if f["crosswalk"] is None:
            return None
        q = pick(rng, (
            "Is there a pedestrian crossing on the way to the intersection ahead?",
            "Does the ego vehicle pass a crosswalk before or at the next junction?",
        ))
        where, truth = self._where(f)
        kind = _kind_words(f["kind"], f["arms"])
        if f["crosswalk"]:
            a = sentence(f"Yes, the path crosses a crosswalk at or before the next intersection, {kind}; {where}")
        else:
            a = sentence(f"No crosswalk lies on the path up to the next intersection, {kind}; {where}")
        return QAPair(q, a, {"crosswalk_ahead": "yes" if f["crosswalk"] else "no", "intersection_kind": f["kind"], **truth})


_TURN_WORDS = {"straight": "go straight", "left": "turn left", "right": "turn right"}


def _join(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " or " + items[-1]


class TopologyQA(QAGenerator):
    category = "topology"
    description = "merges and splits ahead, allowed manoeuvres at the next junction, downstream connectivity"

    def facts(self, scene: QAScene) -> dict[str, Any] | None:
        match = ego_match(scene)
        if match is None:
            return None
        rmap = scene.road_map
        events = merges_and_splits_ahead(rmap, match.lane_id, match.s, EVENT_RANGE_M, prefer=scene.route)
        man = allowed_manoeuvres(rmap, match.lane_id, match.s, JUNCTION_RANGE_M)
        lane = rmap.lanes[match.lane_id]
        return {
            "merge": next((e.distance for e in events if e.kind == "merge"), None),
            "split": next((e.distance for e in events if e.kind == "split"), None),
            "turns": {"straight": man.straight, "left": man.left_turn, "right": man.right_turn},
            "junction_distance": man.junction_distance,
            "successors": len([x for x in lane.successors if rmap.lanes[x].drivable]),
        }

    @property
    def variants(self):
        return (self._merge_split, self._manoeuvres, self._combined, self._connectivity)

    @staticmethod
    def _events_text(f: dict[str, Any]) -> tuple[str, dict[str, Any]]:
        m, s = f["merge"], f["split"]
        truth = {"merge_ahead": "no" if m is None else "yes", "split_ahead": "no" if s is None else "yes"}
        span = f"{EVENT_RANGE_M:.0f} m"
        if m is None and s is None:
            return f"within the next {span} the ego lane neither merges nor splits", truth
        parts = []
        if s is not None:
            parts.append(f"the ego lane splits in about {fmt_m(s)}")
        if m is not None:
            parts.append(f"the ego lane merges with another lane in about {fmt_m(m)}")
        if s is None:
            parts.append("it does not split")
        if m is None:
            parts.append("it does not merge")
        return " and ".join(parts), truth

    def _turns_text(self, f: dict[str, Any]) -> tuple[str, dict[str, Any]] | None:
        turns = f["turns"]
        yes = [_TURN_WORDS[t] for t in ("straight", "left", "right") if turns[t]]
        no = [_TURN_WORDS[t] for t in ("straight", "left", "right") if not turns[t]]
        if not yes:
            return None
        truth = {f"maneuver_{t}": "allowed" if turns[t] else "not_allowed" for t in ("straight", "left", "right")}
        if f["junction_distance"] is None:
            head = f"the ego vehicle can only continue straight, as the next junction is beyond {JUNCTION_RANGE_M:.0f} m"
        else:
            at = "inside the junction it is in," if f["junction_distance"] <= 0 else \
                f"at the junction about {fmt_m(f['junction_distance'])} ahead"
            head = f"{at} the ego vehicle can {_join(yes)}"
        text = head + (f"; it cannot {_join(no)}" if no else "")
        return text, truth

    def _merge_split(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = pick(rng, (
            "Does the current lane merge or split ahead?",
            "Is there a lane merge or a lane split on the ego vehicle's path?",
        ))
        text, truth = self._events_text(f)
        return QAPair(q, sentence(text), truth)

    def _manoeuvres(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair | None:
        got = self._turns_text(f)
        if got is None:
            return None
        q = pick(rng, (
            "Which maneuvers are allowed from the ego lane at the next junction?",
            "Can the ego vehicle go straight, turn left or turn right from its current lane?",
        ))
        return QAPair(q, sentence(got[0]), got[1])

    def _combined(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair | None:
        got = self._turns_text(f)
        if got is None:
            return None
        q = "Does the current lane merge or split, and which maneuvers are allowed?"
        events, truth = self._events_text(f)
        return QAPair(q, sentence(events) + " " + sentence(got[0]), {**truth, **got[1]})

    def _connectivity(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = pick(rng, (
            "Where does the ego lane lead, and how many lanes does it connect to downstream?",
            "How many successor lanes does the ego lane continue into?",
        ))
        n = f["successors"]
        if n == 0:
            a = "The ego lane has no successor lanes in the map; it ends ahead."
        elif n == 1:
            a = "The ego lane continues into one successor lane, without branching."
        else:
            a = f"The ego lane connects to {count_words(n, 'successor lane')} downstream, so the path branches."
        return QAPair(q, a, {"successor_count": n})
