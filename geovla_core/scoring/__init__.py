"""NAVSIM v1.1 PDM scoring (PDMS), faithful to NAVSIM's own scorer, plus open-loop metrics.

Quick use::

    from geovla_core.scoring import PDMScorer, load_scenes, load_predictions
    result = PDMScorer(workers=2).score(load_scenes("scenes.jsonl"), load_predictions("preds.json"))
    print(result.table())

Layers: :mod:`.scene` (the neutral scoring scene), :mod:`.trajectory` (to 41 states), :mod:`.simulation`
(LQR + bicycle), :mod:`.metrics` (NC, DAC, DDC, TTC, EP, C), :mod:`.engine` (one scene's proposals),
:mod:`.pdms` (many scenes, invalid scenes, pool, cache), :mod:`.openloop`, :mod:`.reference_planner`.
"""

from .errors import PredictionError, SceneFormatError, ScoringError
from .io import load_scenes
from .openloop import OpenLoopResult, OpenLoopScorer
from .pdms import PDMScorer
from .predictions import as_trajectory, dump_predictions, load_predictions
from .results import PDMSResult, SceneScore, format_table
from .scene import EgoInit, MapPolygon, ScoringScene, Track, scene_from_dict

__all__ = [
    "EgoInit", "MapPolygon", "OpenLoopResult", "OpenLoopScorer", "PDMSResult", "PDMScorer", "PredictionError",
    "SceneFormatError", "SceneScore", "ScoringError", "ScoringScene", "Track", "as_trajectory",
    "dump_predictions", "format_table", "load_predictions", "load_scenes", "scene_from_dict",
]
