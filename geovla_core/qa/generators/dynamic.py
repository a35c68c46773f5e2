"""Dynamic-object QA (the paper's static-versus-dynamic ablation): traffic participants and motion
states at the scene time, in the same format as Geo-QA.

Distances are from the ego rear axle (the NAVSIM ego pose) to the agent's box centre; "nearby" means
within :data:`NEARBY_M`. Categories: ``dyn_count`` (how many of each kind), ``dyn_lead`` (the vehicle
ahead in the ego's lane: distance, speed), ``dyn_closing`` (agents whose distance to the ego is
shrinking), ``dyn_nearest`` (type, distance and side of the nearest agent), ``dyn_motion`` (ego speed
and acceleration state, moving versus stationary agents).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely

from ...maps.geometry import to_ego, wrap_angle
from ...maps.routing import path_ahead
from ..records import QAPair
from ..scene import QAScene
from .base import QAGenerator, count_words, ego_match, fmt_m, fmt_speed, pick, sentence

__all__ = ["AgentCountQA", "LeadVehicleQA", "ClosingAgentsQA", "NearestAgentQA", "MotionQA", "NEARBY_M"]

NEARBY_M = 50.0
LEAD_RANGE_M = 80.0
LEAD_LATERAL_M = 1.8
CLOSING_RANGE_M = 40.0
CLOSING_RATE_MPS = 0.5
MOVING_MPS = 0.5
ACCEL_MPS2 = 0.3

VEHICLES = ("car", "truck", "bus", "motorcycle", "vehicle", "van", "trailer", "priorityvehicle", "parkedvehicle")
PEDESTRIANS = ("pedestrian",)
CYCLISTS = ("bicycle", "cyclist")
_TYPE_WORDS = {"car": "car", "truck": "truck", "bus": "bus", "motorcycle": "motorcycle", "pedestrian": "pedestrian",
               "bicycle": "cyclist", "cyclist": "cyclist"}
_TRUTH_TYPE = {"car": "car", "truck": "truck", "bus": "bus", "motorcycle": "motorcycle", "pedestrian": "pedestrian",
               "bicycle": "bicycle", "cyclist": "bicycle"}


def _relative(scene: QAScene) -> dict[str, np.ndarray]:
    """Agents in the ego frame: positions, velocities relative to the ego, distances, range rates."""
    def compute() -> dict[str, np.ndarray]:
        agents = scene.agents
        if not agents:
            z = np.zeros((0, 2))
            return {"xy": z, "rel_v": z, "dist": np.zeros(0), "rate": np.zeros(0), "speed": np.zeros(0)}
        xy = to_ego(np.array([a.xy for a in agents], dtype=np.float64), scene.pose)
        h = scene.pose[2]
        c, s = np.cos(h), np.sin(h)
        v_world = np.array([a.velocity for a in agents], dtype=np.float64)
        v_ego = np.column_stack([c * v_world[:, 0] + s * v_world[:, 1], -s * v_world[:, 0] + c * v_world[:, 1]])
        rel_v = v_ego - np.asarray(scene.velocity, dtype=np.float64)
        dist = np.linalg.norm(xy, axis=1)
        rate = np.einsum("ij,ij->i", xy, rel_v) / np.maximum(dist, 1e-6)
        return {"xy": xy, "rel_v": rel_v, "dist": dist, "rate": rate, "speed": np.linalg.norm(v_world, axis=1)}

    return scene.memo("dyn:relative", compute)


def _kind(t: str) -> str:
    return "vehicle" if t in VEHICLES else "pedestrian" if t in PEDESTRIANS else "cyclist" if t in CYCLISTS else "other"


def _side(xy: np.ndarray) -> str:
    ang = np.degrees(np.arctan2(xy[1], xy[0]))
    if -45 <= ang <= 45:
        return "ahead"
    if 45 < ang < 135:
        return "left"
    if -135 < ang < -45:
        return "right"
    return "behind"


_SIDE_WORDS = {"ahead": "ahead of the ego", "behind": "behind the ego", "left": "to the left of the ego",
               "right": "to the right of the ego"}


class AgentCountQA(QAGenerator):
    category = "dyn_count"
    kind = "dynamic"
    description = "how many vehicles, pedestrians and cyclists are near the ego"

    def facts(self, scene: QAScene) -> dict[str, Any] | None:
        rel = _relative(scene)
        near = rel["dist"] <= NEARBY_M
        kinds = [_kind(a.agent_type) for a, n in zip(scene.agents, near) if n]
        return {k: kinds.count(k) for k in ("vehicle", "pedestrian", "cyclist")}

    @property
    def variants(self):
        return (self._all, self._vehicles)

    def _all(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = pick(rng, (
            "How many traffic participants of each kind are near the ego vehicle?",
            "How many vehicles, pedestrians and cyclists are within 50 m of the ego vehicle?",
        ))
        a = (f"Within {NEARBY_M:.0f} m there are {count_words(f['vehicle'], 'other vehicle')}, "
             f"{count_words(f['pedestrian'], 'pedestrian')} and {count_words(f['cyclist'], 'cyclist')}.")
        return QAPair(q, a, {"vehicle_count": f["vehicle"], "pedestrian_count": f["pedestrian"],
                             "cyclist_count": f["cyclist"]})

    def _vehicles(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = pick(rng, ("How many other vehicles are around the ego vehicle?", "How busy is the road around the ego vehicle?"))
        n = f["vehicle"]
        busy = "the road is empty" if n == 0 else "traffic is light" if n <= 3 else "traffic is dense"
        a = sentence(f"{count_words(n, 'other vehicle')} are within {NEARBY_M:.0f} m, so {busy}")
        if n == 1:
            a = a.replace("One other vehicle are", "One other vehicle is")
        return QAPair(q, a, {"vehicle_count": n})


class LeadVehicleQA(QAGenerator):
    category = "dyn_lead"
    kind = "dynamic"
    description = "distance and speed of the vehicle ahead in the ego's lane"

    def facts(self, scene: QAScene) -> dict[str, Any] | None:
        match = ego_match(scene)
        if match is None or not scene.agents:
            return None
        route = path_ahead(scene.road_map, match.lane_id, match.s, LEAD_RANGE_M, prefer=scene.route)
        line = shapely.LineString(route.centerline)
        pts = shapely.points(np.array([a.xy for a in scene.agents], dtype=np.float64))
        s = shapely.line_locate_point(line, pts)
        lateral = shapely.distance(pts, line)
        ego_s = float(shapely.line_locate_point(line, shapely.points(np.asarray(scene.pose[:2]))))
        best = None
        for i, a in enumerate(scene.agents):
            if _kind(a.agent_type) != "vehicle" or lateral[i] > LEAD_LATERAL_M or s[i] - ego_s <= 0.5:
                continue
            if s[i] >= line.length - 1e-6 and shapely.distance(pts[i], shapely.points(route.centerline[-1])) > 1e-3:
                continue  # projects onto the end of the path: it is beyond it, not on it
            if abs(float(wrap_angle(a.heading - scene.pose[2]))) > np.deg2rad(90) and a.speed > MOVING_MPS:
                continue  # oncoming
            d = float(s[i] - ego_s)
            if best is None or d < best[0]:
                best = (d, a)
        if best is None:
            return None
        d, a = best
        return {"distance": d, "speed": a.speed, "type": _TYPE_WORDS.get(a.agent_type, "vehicle"),
                "ego_speed": scene.speed}

    @property
    def variants(self):
        return (self._lead, self._gap)

    def _lead(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = pick(rng, (
            "Is there a lead vehicle in the ego lane, and how far ahead and how fast is it?",
            "How far away is the vehicle in front of the ego vehicle, and what is its speed?",
        ))
        if f["speed"] < MOVING_MPS:
            moving = f"stationary at about {f['speed']:.1f} m/s"
        else:
            moving = f"travelling at about {fmt_speed(f['speed'])}"
        a = f"The lead vehicle, a {f['type']}, is about {fmt_m(f['distance'])} ahead in the ego lane, {moving}."
        return QAPair(q, a, {"lead_distance_m": round(f["distance"], 2), "lead_speed_mps": round(f["speed"], 2)})

    def _gap(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = "How much headway does the ego vehicle have to the vehicle ahead?"
        a = f"The vehicle ahead is about {fmt_m(f['distance'])} away in the same lane."
        return QAPair(q, a, {"lead_distance_m": round(f["distance"], 2)})


class ClosingAgentsQA(QAGenerator):
    category = "dyn_closing"
    kind = "dynamic"
    description = "agents within 40 m whose distance to the ego is shrinking"

    def facts(self, scene: QAScene) -> dict[str, Any] | None:
        rel = _relative(scene)
        near = rel["dist"] <= CLOSING_RANGE_M
        if not near.any():
            return None
        closing = np.flatnonzero(near & (rel["rate"] < -CLOSING_RATE_MPS))
        out: dict[str, Any] = {"count": int(len(closing))}
        if len(closing):
            k = int(closing[np.argmin(rel["dist"][closing])])
            out.update(distance=float(rel["dist"][k]), rate=float(-rel["rate"][k]),
                       type=_TYPE_WORDS.get(scene.agents[k].agent_type, "road user"),
                       side=_side(rel["xy"][k]))
        return out

    @property
    def variants(self):
        return (self._closing,)

    def _closing(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = pick(rng, (
            "Are any agents closing in on the ego vehicle?",
            "Which traffic participants are approaching the ego vehicle?",
            "Is anything getting closer to the ego vehicle?",
        ))
        n = f["count"]
        if n == 0:
            return QAPair(q, f"No agents within {CLOSING_RANGE_M:.0f} m are closing in on the ego vehicle.",
                          {"closing_count": 0})
        verb = "is" if n == 1 else "are"
        a = (f"{count_words(n, 'agent')} {verb} closing in on the ego vehicle; the nearest, a {f['type']} "
             f"{_SIDE_WORDS[f['side']]}, is about {fmt_m(f['distance'])} away and approaching at about "
             f"{f['rate']:.1f} m/s.")
        return QAPair(q, sentence(a), {"closing_count": n, "closing_distance_m": round(f["distance"], 2),
                                                 "closing_speed_mps": round(f["rate"], 2)})


class NearestAgentQA(QAGenerator):
    category = "dyn_nearest"
    kind = "dynamic"
    description = "type, distance and relative position of the nearest traffic participant"

    def facts(self, scene: QAScene) -> dict[str, Any] | None:
        rel = _relative(scene)
        if not len(rel["dist"]) or rel["dist"].min() > NEARBY_M:
            return None
        k = int(np.argmin(rel["dist"]))
        t = scene.agents[k].agent_type
        return {"type": _TRUTH_TYPE.get(t), "word": _TYPE_WORDS.get(t, "road user of unknown type"),
                "distance": float(rel["dist"][k]), "side": _side(rel["xy"][k])}

    @property
    def variants(self):
        return (self._nearest,)

    def _nearest(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = pick(rng, (
            "What is the nearest traffic participant, and where is it relative to the ego vehicle?",
            "Which road user is closest to the ego vehicle, and how far away is it?",
        ))
        a = f"The nearest road user is a {f['word']} about {fmt_m(f['distance'])} away, {_SIDE_WORDS[f['side']]}."
        truth = {"nearest_distance_m": round(f["distance"], 2), "nearest_position": f["side"]}
        if f["type"] is not None:
            truth["nearest_type"] = f["type"]
        return QAPair(q, a, truth)


class MotionQA(QAGenerator):
    category = "dyn_motion"
    kind = "dynamic"
    description = "ego speed and acceleration state; moving versus stationary agents nearby"

    def facts(self, scene: QAScene) -> dict[str, Any] | None:
        rel = _relative(scene)
        near = rel["dist"] <= NEARBY_M
        moving = int(np.sum(near & (rel["speed"] >= MOVING_MPS)))
        ax = float(scene.acceleration[0])
        v = scene.speed
        state = "stopped" if v < MOVING_MPS and abs(ax) < ACCEL_MPS2 else \
            "accelerating" if ax >= ACCEL_MPS2 else "decelerating" if ax <= -ACCEL_MPS2 else "steady"
        return {"speed": v, "state": state, "moving": moving, "stationary": int(near.sum()) - moving}

    @property
    def variants(self):
        return (self._ego, self._agents)

    def _ego(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = pick(rng, (
            "How fast is the ego vehicle going, and is it speeding up or slowing down?",
            "What is the ego vehicle's current motion state?",
        ))
        if f["state"] == "stopped":
            a = f"The ego vehicle is stopped, with a speed of about {f['speed']:.1f} m/s."
        else:
            words = {"accelerating": "is accelerating", "decelerating": "is decelerating",
                     "steady": "is holding a steady speed"}[f["state"]]
            a = f"The ego vehicle is travelling at about {fmt_speed(f['speed'])} and {words}."
        return QAPair(q, a, {"ego_speed_mps": round(f["speed"], 2), "ego_motion": f["state"]})

    def _agents(self, f: dict[str, Any], rng: np.random.Generator) -> QAPair:
        q = pick(rng, (
            "How many of the nearby road users are moving?",
            "Which nearby traffic participants are in motion and which are stationary?",
        ))
        a = (f"Within {NEARBY_M:.0f} m there are {count_words(f['moving'], 'moving agent')} and "
             f"{count_words(f['stationary'], 'stationary agent')}.")
        return QAPair(q, a, {"moving_count": f["moving"], "stationary_count": f["stationary"]})
