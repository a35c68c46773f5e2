"""Shared machinery of the built-in generators: phrasing choice, rounding, ordinal and number words."""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np

from ..records import QAPair
from ..scene import QAScene

__all__ = ["QAGenerator", "Variant", "ordinal", "count_words", "ego_match", "fmt_m", "fmt_speed", "pick", "sentence"]

Variant = Callable[[dict[str, Any], np.random.Generator], "QAPair | None"]

_ORD = ["zeroth", "first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth", "ninth", "tenth"]
_CARD = ["no", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "eleven", "twelve"]


def ordinal(n: int) -> str:
    return _ORD[n] if 0 <= n < len(_ORD) else f"{n}th"


def count_words(n: int, noun: str, plural: str | None = None) -> str:
    """``"one lane"``, ``"3 lanes"``: words up to twelve, digits above."""
    word = _CARD[n] if 0 <= n < len(_CARD) else str(n)
    return f"{word} {noun if n == 1 else (plural or noun + 's')}"


def fmt_m(x: float, decimals: int | None = None) -> str:
    """Distances as a person says them: one decimal under 10 m, whole metres under 100 m, else 5 m steps
    (``decimals`` forces a fixed number of decimals)."""
    if decimals is not None:
        return f"{x:.{decimals}f} m"
    if x < 10:
        return f"{x:.1f} m"
    if x < 100:
        return f"{x:.0f} m"
    return f"{5 * round(x / 5):.0f} m"


def fmt_speed(v: float) -> str:
    return f"{v:.1f} m/s ({v * 3.6:.0f} km/h)"


def pick(rng: np.random.Generator, options: Sequence[str]) -> str:
    return options[int(rng.integers(len(options)))]


class QAGenerator:
    """A category's generator: compute the facts at a scene once, then phrase one question variant.

    Subclasses set ``category``, ``kind`` and ``description`` and implement :meth:`facts` (None when the
    category has nothing meaningful to say at the scene) and :attr:`variants` (callables
    ``(facts, rng) -> QAPair | None``; a variant returns None when the facts it needs are missing).
    """

    category: str = ""
    kind: str = "static"
    description: str = ""

    def facts(self, scene: QAScene) -> dict[str, Any] | None:
        raise NotImplementedError

    @property
    def variants(self) -> Sequence[Variant]:
        raise NotImplementedError

    @property
    def facts_key(self) -> str:
        """The scene memo key of this generator's facts (a Geo-QA build computes them once per scene)."""
        return f"qa:{type(self).__module__}.{type(self).__qualname__}"

    def generate(self, scene: QAScene, rng: np.random.Generator) -> QAPair | None:
        """One question-answer pair about ``scene``, or None. Deterministic for ``rng``'s state."""
        facts = scene.memo(self.facts_key, lambda: self.facts(scene))
        if facts is None:
            return None
        order = rng.permutation(len(self.variants))
        for i in order:
            pair = self.variants[int(i)](facts, rng)
            if pair is not None:
                return pair
        return None

    def __repr__(self) -> str:
        return f"{type(self).__name__}(category={self.category!r}, kind={self.kind!r})"


def ego_match(scene: QAScene):
    """The ego lane at the scene's pose (memoised per scene), or None when the ego is in no lane."""
    from ...maps.queries import ego_lane

    return scene.memo("ego_lane", lambda: ego_lane(scene.road_map, scene.pose))


def sentence(text: str) -> str:
    """Capitalise the first letter and end with a full stop."""
    text = text.strip()
    text = text[:1].upper() + text[1:]
    return text if text.endswith((".", "!", "?")) else text + "."
