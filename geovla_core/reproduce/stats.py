"""Paired differences over scenes and seeds, with a 95 % bootstrap interval that resamples both."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np


def score_matrix(per_seed: Sequence[Mapping[str, float]], tokens: Sequence[str]) -> np.ndarray:
    """``(seeds, scenes)`` PDMS; a scene a run could not score (NaN or absent) counts 0, never improving a row."""
    out = np.zeros((len(per_seed), len(tokens)))
    for s, scores in enumerate(per_seed):
        for j, t in enumerate(tokens):
            v = scores.get(t, np.nan)
            out[s, j] = v if np.isfinite(v) else 0.0
    return out


def paired_bootstrap(diff: np.ndarray, draws: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """Mean of a ``(seeds, scenes)`` paired-difference matrix and its 95 % percentile interval, drawing
    seeds and scenes with replacement (two-way bootstrap: seed noise and scene sampling both count)."""
    diff = np.asarray(diff, dtype=float)
    if diff.ndim != 2 or diff.size == 0:
        return float("nan"), float("nan"), float("nan")
    n_seeds, n_scenes = diff.shape
    rng = np.random.default_rng(seed)
    means = np.empty(draws)
    for k in range(draws):
        s = rng.integers(0, n_seeds, n_seeds)
        j = rng.integers(0, n_scenes, n_scenes)
        means[k] = diff[np.ix_(s, j)].mean()
    lo, hi = np.percentile(means, [2.5, 97.5])
    return float(diff.mean()), float(lo), float(hi)
