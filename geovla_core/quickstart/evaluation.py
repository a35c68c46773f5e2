"""Scoring planners on the held-out scenes: PDMS (NAVSIM v1.1) plus open-loop L2, and reference rows."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..planner import VLAPlanner
from ..plugins import get_registry
from ..types import Trajectory
from .report import Row

PLAN_BATCH = 32


def pick_eval_indices(n: int, max_scenes: int, seed: int) -> list[int]:
    """A seeded, sorted subset of at most ``max_scenes`` of ``n`` scenes."""
    if n <= max_scenes:
        return list(range(n))
    return sorted(np.random.default_rng(seed).choice(n, size=max_scenes, replace=False).tolist())


def constant_velocity(scene: Any) -> Trajectory:
    """The constant-velocity baseline: keep the current speed and heading for the whole horizon."""
    vx, vy = scene.ego_state.velocity
    t = scene.expert.interval_s * np.arange(1, scene.expert.num_poses + 1)
    return Trajectory(np.column_stack([vx * t, vy * t, np.zeros_like(t)]), scene.expert.interval_s)


BLANK_GRAY = 128


def blank_images(inputs: Sequence[Any]) -> list[Any]:
    """The same planning inputs with every image replaced by a uniform mid-gray one of the same size.

    Scoring a planner on these (the quickstart's "blank image" rows) shows whether its plans depend on
    the camera: the history, ego state and command are unchanged. A uniform image is out of distribution
    for a planner trained on camera views, so the score is not "what vision is worth" (it moves with the
    gray level).
    """
    import dataclasses

    return [dataclasses.replace(x, image=np.full_like(x.image, BLANK_GRAY),
                                past_images=tuple(np.full_like(p, BLANK_GRAY) for p in x.past_images))
            for x in inputs]


class Evaluator:
    """Scores predictions on a fixed set of held-out scenes, through the registered scorers."""

    def __init__(self, dataset: Any, indices: Sequence[int], out: Path, workers: int = 2):
        from ..scoring.from_scene import scoring_scene

        self.dataset, self.indices = dataset, list(indices)
        self.scenes = [dataset.scene(i, load_image=False) for i in self.indices]
        self.scoring = [scoring_scene(s) for s in self.scenes]
        scorers = get_registry("scorer")
        self.pdms = scorers.get("pdms")(workers=workers, cache_dir=str(out / "pdms_cache"))
        self.openloop = scorers.get("openloop")()
        self.csv_dir = out / "per_scene"
        self.csv_dir.mkdir(parents=True, exist_ok=True)

    def score(self, method: str, predictions: dict[str, Trajectory]) -> Row:
        result = self.pdms.score(self.scoring, predictions)
        result.to_csv(self.csv_dir / f"{re.sub(r'[^A-Za-z0-9]+', '_', method).strip('_').lower()}.csv")
        l2 = self.openloop.score(self.scoring, predictions).summary()
        scores = {sc.token: (float(sc.score) if sc.valid else float("nan")) for sc in result.scenes}
        return Row(method, result.summary(), {k: l2[k] for k in ("l2_1s", "l2_2s", "l2_3s", "l2_avg")}, scores)

    def reference_rows(self) -> list[Row]:
        expert = {s.token: s.expert for s in self.scenes}
        cv = {s.token: constant_velocity(s) for s in self.scenes}
        return [self.score("Expert (logged / IDM)", expert), self.score("Constant velocity", cv)]

    def predict(self, planner: Any, blank: bool = False) -> dict[str, Trajectory]:
        """The planner's trajectories through its own inference interface, batched when it offers it
        (``blank``: every image replaced by a uniform gray one, see :func:`blank_images`)."""
        from ..recipe.plan_samples import planner_dataset

        dataset = planner_dataset(self.dataset, planner)  # with the earlier frames of a planner reading them
        preds: dict[str, Trajectory] = {}
        for start in range(0, len(self.indices), PLAN_BATCH):
            idx = self.indices[start:start + PLAN_BATCH]
            samples = [dataset[i] for i in idx]
            inputs = [s.input for s in samples]
            if blank:
                inputs = blank_images(inputs)
            if isinstance(planner, VLAPlanner):
                planner.eval()
                trajs = planner.plan_batch(inputs)
            else:
                trajs = [planner.plan(x) for x in inputs]
            preds.update({s.scene.token: t for s, t in zip(samples, trajs)})
        return preds

    def evaluate_planner(self, method: str, planner: Any, blank: bool = False) -> tuple[Row, dict[str, Trajectory]]:
        preds = self.predict(planner, blank)
        return self.score(method, preds), preds
