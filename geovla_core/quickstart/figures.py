"""Bird's-eye figures of turning and curved scenes, as the paper's qualitative figure: per planner, the
expert, the baseline and the Geo-VLA trajectory on the map around the ego with the other vehicles.

The drawing and the scene choice are :mod:`geovla_core.reproduce.figures`' (only scenes whose expert turns
or curves; both axes labelled; a legend in every panel)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

from ..reproduce.figures import curved_scene_indices, draw_qualitative
from ..types import Trajectory


def turning_indices(dataset: Any, indices: Sequence[int], k: int) -> list[int]:
    """Up to ``k`` of ``indices`` whose expert turns or follows a curve (the strongest first)."""
    return curved_scene_indices(dataset, indices, k)


def draw_turning_figures(dataset: Any, indices: Sequence[int], predictions: Mapping[str, Mapping[str, Trajectory]],
                         out_dir: Path, k: int) -> list[Path]:
    """One PNG per planner (``turning_<planner>.png``): a row per turning / curved scene with the front image
    and the bird's-eye map holding every method of that planner (baseline, + Geo-VLA) and the expert."""
    rows = turning_indices(dataset, indices, k)
    if not rows:
        return []
    tokens = [dataset.scene(i, load_image=False).token for i in rows]
    planners: dict[str, list[str]] = {}
    for method in predictions:
        planners.setdefault(method.split(" + ")[0], []).append(method)
    paths = []
    for planner, methods in planners.items():
        poses = {m: {t: predictions[m][t].poses for t in tokens if t in predictions[m]} for m in methods}
        path = draw_qualitative(dataset, tokens, poses, Path(out_dir) / f"turning_{planner.lower().replace(' ', '_')}.png",
                                f"{planner}: turning and curved scenes on the held-out maps")
        if path is not None:
            paths.append(path)
    return paths
