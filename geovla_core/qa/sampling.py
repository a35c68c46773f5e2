"""Category-balanced sampling (paper appendix A: 3,000 samples, 600 for each of the five categories).

N samples are split evenly across the categories (the first ``N mod k`` categories get one more).
A category draws only from the scenes where it has a meaningful answer (its generator does not
return None). With enough such scenes each is used at most once per category; with fewer, scenes are
reused, each time trying for a question not asked about that scene yet. Everything is deterministic
for a seed: each category has its own random stream, so adding a category does not change the others.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from ..errors import DatasetError
from .records import QAPair
from .scene import QAScene

__all__ = ["Sample", "quotas", "balanced_samples", "draw_samples", "eligible_scenes"]

_MAX_RETRIES = 8


@dataclass(frozen=True)
class Sample:
    scene: Any  # the QAScene (or its SceneFacts) the pair is about
    category: str
    generator: str
    pair: QAPair


def quotas(n: int, categories: Sequence[str]) -> dict[str, int]:
    """``n`` split evenly over ``categories`` (remainder to the first ones)."""
    if n < 0:
        raise ValueError(f"number of samples must be >= 0, got {n}")
    if not categories:
        raise ValueError("no categories to sample")
    base, extra = divmod(n, len(categories))
    return {c: base + (1 if i < extra else 0) for i, c in enumerate(categories)}


def _stream(seed: int, category: str) -> np.random.Generator:
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, *category.encode()])


def eligible_scenes(scenes: Sequence[QAScene], generators: Sequence[Any], seed: int = 0,
                    progress: Callable[[Iterable], Iterable] | None = None) -> list[int]:
    """Indices of the scenes where at least one of ``generators`` (one category) has an answer."""
    out = []
    it = range(len(scenes)) if progress is None else progress(range(len(scenes)))
    for i in it:
        rng = np.random.default_rng([seed & 0xFFFFFFFF, i])
        if any(g.generate(scenes[i], rng) is not None for g in generators):
            out.append(i)
    return out


def balanced_samples(
    scenes: Sequence[QAScene],
    generators: dict[str, Sequence[tuple[str, Any]]],
    n: int,
    seed: int = 0,
    *,
    progress: Callable[..., Any] | None = None,
) -> list[Sample]:
    """``n`` samples balanced over the categories of ``generators`` (category -> [(name, generator)]).

    Raises :class:`DatasetError` naming the category when no scene has an answer for it. The result is
    shuffled (deterministically) so categories interleave.
    """
    if not scenes:
        raise DatasetError("no scenes to build Geo-QA from")
    eligible = {cat: eligible_scenes(scenes, [g for _, g in gens], seed) for cat, gens in generators.items()}
    return draw_samples(scenes, eligible, generators, n, seed, progress=progress)


def draw_samples(
    scenes: Sequence[Any],
    eligible: Mapping[str, Sequence[int]],
    generators: Mapping[str, Sequence[tuple[str, Any]]],
    n: int,
    seed: int = 0,
    *,
    resolve: Callable[[int, Any], Any] | None = None,
    progress: Callable[..., Any] | None = None,
) -> list[Sample]:
    """The draw of :func:`balanced_samples` once each category's eligible scene indices are known.

    ``scenes`` are QA scenes or :class:`~geovla_core.qa.scan.SceneFacts` (anything with a
    ``token`` and the ``memo`` the generators read); ``resolve(index, generator)`` gives the object a
    generator is asked about when that is not ``scenes[index]`` itself.
    """
    if not scenes:
        raise DatasetError("no scenes to build Geo-QA from")
    cats = list(generators)
    want = quotas(n, cats)
    samples: list[Sample] = []
    bar = progress(total=n, desc="Geo-QA", unit="sample") if progress is not None else None
    for cat in cats:
        gens = list(generators[cat])
        rng = _stream(seed, cat)
        elig = list(eligible[cat])
        if not elig and want[cat]:
            raise DatasetError(f"category {cat!r}: none of the {len(scenes)} scenes has an answer for it; "
                               f"add scenes where it applies or leave the category out")
        asked: dict[str, set[str]] = defaultdict(set)
        order: list[int] = []
        while len(order) < want[cat]:
            order.extend(int(i) for i in rng.permutation(elig))
        for idx in order[: want[cat]]:
            token = scenes[idx].token
            best = None
            for _ in range(_MAX_RETRIES):
                name, gen = gens[int(rng.integers(len(gens)))]
                pair = gen.generate(scenes[idx] if resolve is None else resolve(idx, gen), rng)
                if pair is None:
                    continue
                best = best or (name, pair)
                if pair.question not in asked[token]:
                    best = (name, pair)
                    break
            if best is None:  # the eligibility draw found an answer: retry with other streams
                raise DatasetError(f"category {cat!r}: scene {token} stopped yielding answers")
            asked[token].add(best[1].question)
            samples.append(Sample(scenes[idx], cat, best[0], best[1]))
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    perm = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x5EED]).permutation(len(samples))
    return [samples[int(i)] for i in perm]
