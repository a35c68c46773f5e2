"""NAVSIM v1.1 PDM scoring (PDMS), faithful to NAVSIM's own scorer, plus open-loop metrics.

Quick use::

    from geovla_core.scoring import PDMScorer, load_scenes, load_predictions
    result = PDMScorer(workers=2).score(load_scenes("scenes.jsonl"), load_predictions("preds.json"))
    print(result.table())

Layers: :mod:`.scene` (the neutral scoring scene), :mod:`.trajectory` (to 41 states), :mod:`.simulation`
(LQR + bicycle), :mod:`.metrics` (NC, DAC, DDC, TTC, EP, C), :mod:`.engine` (one scene's proposals),
:mod:`.pdms` (many scenes, invalid scenes, pool, cache), :mod:`.openloop`, :mod:`.reference_planner`.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "PredictionError": "errors",
    "SceneFormatError": "errors",
    "ScoringError": "errors",
    "load_scenes": "io",
    "OpenLoopResult": "openloop",
    "OpenLoopScorer": "openloop",
    "PDMScorer": "pdms",
    "as_trajectory": "predictions",
    "dump_predictions": "predictions",
    "load_predictions": "predictions",
    "PDMSResult": "results",
    "SceneScore": "results",
    "format_table": "results",
    "EgoInit": "scene",
    "MapPolygon": "scene",
    "ScoringScene": "scene",
    "Track": "scene",
    "scene_from_dict": "scene",
}

__all__ = [
    "EgoInit", "MapPolygon", "OpenLoopResult", "OpenLoopScorer", "PDMSResult", "PDMScorer", "PredictionError",
    "SceneFormatError", "SceneScore", "ScoringError", "ScoringScene", "Track", "as_trajectory",
    "dump_predictions", "format_table", "load_predictions", "load_scenes", "scene_from_dict",
]


def __getattr__(name: str) -> Any:
    # imported on first use: the built-in scorer plugin registers through this package without
    # loading scipy and the simulator (``geovla plugins`` stays fast)
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
