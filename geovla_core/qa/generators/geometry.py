"""The ``geometry`` category: straight or turning road ahead, curve direction, heading change, radius."""

from __future__ import annotations

from typing import Any

import numpy as np

from ...maps.shape import road_shape_ahead
from ..records import QAPair
from ..scene import QAScene
from .base import QAGenerator, ego_match, pick

__all__ = ["GeometryQA", "LOOKAHEAD_M", "MIN_LOOKAHEAD_M"]

LOOKAHEAD_M = 50.0
MIN_LOOKAHEAD_M = 20.0
"""Below this much mapped road ahead (a dead end, the map's edge) the shape is not worth asking about."""


def _radius_words(r: float) -> str:
    step = 5 if r < 100 else 10 if r < 500 else 50
    return f"{step * round(r / step):.0f} m"


class GeometryQA(QAGenerator):
    category = "geometry"
    description = "straight or turning road shape, curve direction and curvature over the next 50 m"

    def facts(self, scene: QAScene) -> dict[str, Any] | None:
        match = ego_match(scene)
        if match is None:
            return None
        shape = road_shape_ahead(scene.road_map, match.lane_id, match.s, LOOKAHEAD_M, prefer=scene.route)
        if shape.distance < MIN_LOOKAHEAD_M:
            return None
        direction = {"straight": "straight", "curve_left": "left", "curve_right": "right"}[shape.kind]
        return {"shape": direction, "distance": shape.distance, "change_deg": abs(shape.heading_change_deg),
                "radius": shape.turn_radius}

    @property
    def variants(self):
        return (self._shape, self._sharpness)

    def _shape(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = pick(rng, (
            "Is the road straight or turning, and in which direction does it curve?",
            "Does the road ahead of the ego vehicle bend, and if so which way?",
            "What is the shape of the road in front of the ego vehicle?",
        ))
        dist = f"{10 * round(f['distance'] / 10):.0f} m"
        if f["shape"] == "straight":
            a = f"The road ahead is straight for the next {dist}."
            return QAPair(q, a, {"road_shape": "straight"})
        a = f"The road curves to the {f['shape']} ahead, with a radius of about {_radius_words(f['radius'])}."
        return QAPair(q, a, {"road_shape": f["shape"], "radius_m": round(f["radius"], 2)})

    def _sharpness(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = pick(rng, (
            "How sharply does the road bend over the next stretch?",
            "By how much does the road heading change ahead of the ego vehicle?",
            "How strong is the curvature of the road ahead?",
        ))
        dist = f"{10 * round(f['distance'] / 10):.0f} m"
        deg = f"{f['change_deg']:.0f} degrees"
        if f["shape"] == "straight":
            a = f"Over the next {dist} the heading changes by only about {deg}, so the road is essentially straight."
            return QAPair(q, a, {"road_shape": "straight", "heading_change_deg": round(f["change_deg"], 2)})
        a = (f"Over the next {dist} the road turns about {deg} to the {f['shape']}, "
             f"which corresponds to a radius of roughly {_radius_words(f['radius'])}.")
        return QAPair(q, a, {"road_shape": f["shape"], "heading_change_deg": round(f["change_deg"], 2),
                             "radius_m": round(f["radius"], 2)})
