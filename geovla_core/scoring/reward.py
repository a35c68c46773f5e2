"""PDMS as a reward: many sampled plans per scene scored through :class:`PDMScorer`'s batch path.

    reward = PDMSReward(scoring_scenes)                  # e.g. scoring_scene(s) for each planning scene
    r = reward(["tok-a", "tok-a", "tok-b"], poses)       # (3,) PDMS in [0, 1]; invalid plans get 0

A group of G plans of one scene is scored in G rounds of one plan per scene (the scorer takes one
prediction per token), all with one scorer whose memo keeps each scene's prepared map and its reference
(PDM-Closed) metrics, so a scene's reference is planned once however many plans it gets. ``samples_per_s``
is the measured reward throughput.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from .pdms import PDMScorer
from .scene import ScoringScene


class PDMSReward:
    def __init__(self, scenes: Iterable[ScoringScene] | Mapping[str, ScoringScene], scorer: PDMScorer | None = None,
                 interval_s: float = 0.5, invalid_reward: float = 0.0) -> None:
        items = list(scenes.values()) if isinstance(scenes, Mapping) else list(scenes)
        self.scenes = {s.token: s for s in items}
        self.scorer = scorer or PDMScorer()
        self.interval_s = float(interval_s)
        self.invalid_reward = float(invalid_reward)
        self.samples, self.seconds = 0, 0.0

    @property
    def samples_per_s(self) -> float:
        return self.samples / self.seconds if self.seconds > 0 else float("nan")

    def __call__(self, tokens: Sequence[str], poses: np.ndarray) -> np.ndarray:
        """PDMS of ``poses[i]`` (``(n, 3)`` in the ego frame) in scene ``tokens[i]``."""
        poses = np.asarray(poses, dtype=np.float64)
        if len(tokens) != len(poses):
            raise ValueError(f"PDMSReward: {len(tokens)} tokens for {len(poses)} plans")
        unknown = sorted({t for t in tokens if t not in self.scenes})
        if unknown:
            raise KeyError(f"PDMSReward: no scoring scene for token(s) {unknown[:5]}")
        t0 = time.perf_counter()
        rounds: list[dict[str, int]] = []
        for i, tok in enumerate(tokens):
            for r in rounds:
                if tok not in r:
                    r[tok] = i
                    break
            else:
                rounds.append({tok: i})
        out = np.full(len(tokens), self.invalid_reward)
        for r in rounds:
            preds: dict[str, Any] = {tok: {"poses": poses[i].tolist(), "interval_length": self.interval_s}
                                     for tok, i in r.items()}
            result = self.scorer.score([self.scenes[t] for t in r], preds)
            for sc in result.scenes:
                if sc.valid and np.isfinite(sc.score):
                    out[r[sc.token]] = float(sc.score)
        self.seconds += time.perf_counter() - t0
        self.samples += len(tokens)
        return out
