"""Bird's-eye figures of turning scenes, as the paper's Figure 3: predicted (red) versus expert (green)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..scenes.bev import draw_map_ego
from ..types import Command, Trajectory

TURNING = {Command.LEFT, Command.RIGHT}


def turning_indices(dataset: Any, indices: Sequence[int], k: int) -> list[int]:
    """Up to ``k`` scenes whose command is a turn (or whose expert turns by more than 20 degrees)."""
    chosen = []
    for i in indices:
        scene = dataset.scene(i, load_image=False)
        if scene.command in TURNING or abs(float(scene.expert.poses[-1, 2])) > np.radians(20):
            chosen.append(i)
        if len(chosen) == k:
            break
    return chosen


def _plot_trajectory(ax, traj: Trajectory, colour: str, label: str) -> None:
    xy = traj.with_anchor()
    ax.plot(-xy[:, 1], xy[:, 0], "-o", color=colour, ms=3, lw=1.8, label=label)


def draw_turning_figures(dataset: Any, indices: Sequence[int], predictions: Mapping[str, Mapping[str, Trajectory]],
                         out_dir: Path, k: int, radius: float = 50.0) -> list[Path]:
    """One PNG per planner: a row per turning scene with the front image, then each method's
    prediction (red) against the expert (green) on the map around the ego."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    rows = turning_indices(dataset, indices, k)
    if not rows:
        return []
    planners: dict[str, list[str]] = {}
    for method in predictions:
        planners.setdefault(method.split(" + ")[0], []).append(method)
    paths = []
    for planner, methods in planners.items():
        fig, axes = plt.subplots(len(rows), 1 + len(methods), figsize=(4.2 * (1 + len(methods)), 3.6 * len(rows)),
                                 squeeze=False)
        for r, i in enumerate(rows):
            scene = dataset.scene(i)
            axes[r, 0].imshow(scene.image, interpolation="nearest")
            axes[r, 0].set_title(f"{scene.map_ref.name}: {scene.command.name.lower()}", fontsize=9)
            axes[r, 0].axis("off")
            rmap = scene.load_map()
            reach = max(np.abs(t.poses[:, :2]).max() for t in
                        [scene.expert, *(predictions[m][scene.token] for m in methods)])
            view = float(np.clip(1.4 * reach, 15.0, radius))  # zoom to the trajectories
            for c, method in enumerate(methods, start=1):
                ax = axes[r, c]
                draw_map_ego(ax, rmap, scene.ego_pose, view)
                _plot_trajectory(ax, scene.expert, "#2ca02c", "expert")
                _plot_trajectory(ax, predictions[method][scene.token], "#d62728", "predicted")
                ax.set_xlim(-view / 2, view / 2)
                ax.set_ylim(-view / 6, view)
                ax.set_aspect("equal")
                ax.set_facecolor("#6d7f5c")
                ax.set_title(method, fontsize=9)
                ax.set_xlabel("right (m)", fontsize=7)
                ax.tick_params(labelsize=7)
                if r == 0 and c == 1:
                    ax.legend(loc="lower right", fontsize=7)
        fig.tight_layout()
        path = out_dir / f"turning_{planner.lower().replace(' ', '_')}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths
