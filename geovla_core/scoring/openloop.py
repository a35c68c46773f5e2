"""Open-loop metrics: L2 displacement at 1, 2 and 3 s against the logged expert, and collision rate.

L2 at t: distance between the predicted and the expert rear-axle position at t (both linearly
interpolated, the current pose at t = 0 prepended). Collision: at each predicted pose up to 5 s, the ego box
(Pacifica, at the predicted rear-axle pose, no re-simulation) intersects a logged object of the nearest 10 Hz
frame; the rate is the fraction of scenes with at least one such contact.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .constants import DT, NUM_OBSERVATION_FRAMES
from .ego_box import ego_coords, polygons
from .errors import PredictionError
from .observation import Observation
from .predictions import as_trajectory
from .scene import ScoringScene
from .trajectory import relative_to_absolute

L2_TIMES_S = (1.0, 2.0, 3.0)


@dataclass
class OpenLoopSceneScore:
    token: str
    valid: bool
    reason: str | None = None
    l2: dict[float, float] = field(default_factory=dict)
    collision: bool = False


@dataclass
class OpenLoopResult:
    scenes: list[OpenLoopSceneScore]

    def summary(self) -> dict[str, Any]:
        valid = [s for s in self.scenes if s.valid]
        out: dict[str, Any] = {"n_scenes": len(self.scenes), "n_valid": len(valid),
                               "n_invalid": len(self.scenes) - len(valid)}
        for t in L2_TIMES_S:
            out[f"l2_{t:g}s"] = float(np.mean([s.l2[t] for s in valid])) if valid else math.nan
        out["l2_avg"] = float(np.mean([out[f"l2_{t:g}s"] for t in L2_TIMES_S])) if valid else math.nan
        out["collision_rate"] = float(np.mean([s.collision for s in valid])) if valid else math.nan
        out["invalid"] = [(s.token, s.reason) for s in self.scenes if not s.valid]
        return out

    def table(self) -> str:
        s = self.summary()
        cols = [f"L2@{t:g}s" for t in L2_TIMES_S] + ["L2avg", "Col%"]
        vals = [s[f"l2_{t:g}s"] for t in L2_TIMES_S] + [s["l2_avg"], 100.0 * s["collision_rate"]]
        lines = ["  ".join(f"{c:>7}" for c in cols), "  ".join(f"{v:7.3f}" for v in vals),
                 f"scenes: {s['n_scenes']}  valid: {s['n_valid']}  invalid: {s['n_invalid']}"]
        lines += [f"  invalid {t}: {r}" for t, r in s["invalid"]]
        return "\n".join(lines)

    def to_csv(self, path: str | Path) -> None:
        from ..atomic import atomic_file

        with atomic_file(path, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(["token", "valid", *[f"l2_{t:g}s" for t in L2_TIMES_S], "collision", "reason"])
            for s in self.scenes:
                w.writerow([s.token, int(s.valid), *[repr(s.l2[t]) if s.valid else "" for t in L2_TIMES_S],
                            int(s.collision) if s.valid else "", s.reason or ""])


def _positions_at(poses: np.ndarray, interval: float, times: np.ndarray) -> np.ndarray:
    t = np.arange(len(poses) + 1) * interval
    xy = np.vstack([[0.0, 0.0], poses[:, :2]])
    return np.stack([np.interp(times, t, xy[:, 0]), np.interp(times, t, xy[:, 1])], axis=-1)


def score_open_loop(scene: ScoringScene, prediction: Any, obs: Observation | None = None) -> OpenLoopSceneScore:
    token = scene.token
    if prediction is None:
        return OpenLoopSceneScore(token, False, "no prediction for this scene")
    if scene.expert_trajectory is None:
        return OpenLoopSceneScore(token, False, "scene has no expert trajectory (ground truth)")
    try:
        traj = as_trajectory(prediction, where=f"prediction for {token}")
    except PredictionError as exc:
        return OpenLoopSceneScore(token, False, str(exc))
    expert = scene.expert_trajectory
    if len(expert) * scene.expert_interval_s < max(L2_TIMES_S) - 1e-9:
        return OpenLoopSceneScore(token, False, "expert trajectory shorter than 3 s")
    times = np.asarray(L2_TIMES_S)
    d = np.linalg.norm(_positions_at(traj.poses, traj.interval_s, times)
                       - _positions_at(expert, scene.expert_interval_s, times), axis=-1)
    obs = obs if obs is not None else Observation.from_tracks(scene.tracks)
    collided = False
    if len(obs.tokens):
        e = scene.ego
        world = relative_to_absolute(np.array([e.x, e.y, e.heading]), traj.poses)
        frames = np.rint((np.arange(1, len(world) + 1) * traj.interval_s) / DT).astype(int)
        keep = frames < NUM_OBSERVATION_FRAMES
        coords = ego_coords(world[keep][None])[0]
        from .ego_box import CENTER, EGO_RADIUS

        inp, _ = obs.query_same_frame(polygons(coords), coords[:, CENTER], EGO_RADIUS, frames[keep])
        collided = len(inp) > 0
    return OpenLoopSceneScore(token, True, None, {t: float(v) for t, v in zip(L2_TIMES_S, d)}, collided)


class OpenLoopScorer:
    """L2 at 1/2/3 s and collision rate; ``score(scenes, predictions)`` like :class:`.pdms.PDMScorer`."""

    name = "openloop"

    def __init__(self, **_: Any):
        pass

    def score(self, scenes: Iterable[ScoringScene] | Mapping[str, ScoringScene],
              predictions: Mapping[str, Any]) -> OpenLoopResult:
        scene_list = list(scenes.values()) if isinstance(scenes, Mapping) else list(scenes)
        unknown = sorted(set(predictions) - {s.token for s in scene_list})
        if unknown:
            raise PredictionError(f"{len(unknown)} prediction(s) name unknown scene tokens, e.g. {unknown[:5]}")
        return OpenLoopResult([score_open_loop(s, predictions.get(s.token)) for s in scene_list])
