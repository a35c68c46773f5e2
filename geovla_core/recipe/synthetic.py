"""A synthetic, Geo-QA-shaped dataset for tests and smoke runs: drawn road views whose answers state their geometry.

Each image is a procedural front view (grey road under a sky, solid outer and dashed inner lane
lines converging to a vanishing point, bent left or right by a curvature) and each answer states
the lane count, the ego lane and the curve direction, so an answer is a function of what is drawn.
This is *not* Geo-QA built from maps (see :mod:`geovla_core.qa`); it has the same item shape.
"""

from __future__ import annotations

from typing import Any

import numpy as np

_CURVES = ("curves to the left", "is straight", "curves to the right")
_ORDINAL = ("first", "second", "third", "fourth")
_QUESTIONS = {
    "lane": "How many lanes are there, and which one is the ego vehicle in?",
    "geometry": "What is the road curvature ahead?",
}


def render_road(lanes: int, ego_lane: int, curve: int, height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    """One ``(height, width, 3)`` uint8 view; ``curve`` in {-1, 0, 1} is left/straight/right."""
    horizon = int(height * rng.uniform(0.35, 0.45))
    img = np.empty((height, width, 3), np.float32)
    img[:horizon] = np.array([0.55, 0.7, 0.9]) * rng.uniform(0.8, 1.1)
    img[horizon:] = rng.uniform(0.25, 0.4)
    ys = np.arange(horizon, height)
    t = (ys - horizon) / max(1, height - 1 - horizon)  # 0 at the horizon, 1 at the bottom row
    lane_w = width * rng.uniform(0.32, 0.42) * 3 / max(lanes, 3)
    ego_center = width / 2 + rng.uniform(-0.08, 0.08) * lane_w
    vp = width / 2 + curve * width * rng.uniform(0.25, 0.4)  # curves shift the far end sideways
    bend = curve * width * rng.uniform(0.15, 0.25)
    xs = np.arange(width)[None, :]
    for k in range(lanes + 1):
        x_bottom = ego_center + (k - ego_lane - 0.5) * lane_w
        x = vp + (x_bottom - vp) * t + bend * (1 - t) ** 2 * t * 4  # a gentle quadratic bow
        half = 0.4 + 1.6 * t
        on = np.abs(xs - x[:, None]) <= half[:, None]
        if 0 < k < lanes:  # dashed inner lines
            on &= (((np.log1p(6 * t) * 9).astype(int) % 2) == 0)[:, None]
        img[ys[:, None].repeat(width, 1)[on], np.broadcast_to(xs, on.shape)[on]] = 0.95
    img += rng.normal(0, 0.03, img.shape)
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def make_synthetic_geoqa(n: int, seed: int = 0, height: int = 96, width: int = 96) -> list[dict[str, Any]]:
    """``n`` samples ``{"image", "question", "answer", "text", "category", "id"}``, deterministic for ``seed``."""
    rng = np.random.default_rng(seed)
    items = []
    for i in range(n):
        lanes = int(rng.integers(1, 5))
        ego = int(rng.integers(0, lanes))
        curve = int(rng.integers(-1, 2))
        category = "lane" if i % 2 == 0 else "geometry"
        answer = (f"There {'is' if lanes == 1 else 'are'} {lanes} lane{'s' if lanes > 1 else ''} and the ego vehicle is "
                  f"in the {_ORDINAL[ego]} lane from the left. The road {_CURVES[curve + 1]}.")
        items.append({"image": render_road(lanes, ego, curve, height, width, rng), "question": _QUESTIONS[category],
                      "answer": answer, "text": answer, "category": category, "id": f"synthetic_{i:05d}"})
    return items
