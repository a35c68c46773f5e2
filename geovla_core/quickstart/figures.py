"""The paper's qualitative figure: turning and curved scenes, the expert, the baseline and the Geo-VLA trajectory
on the bird's-eye map around the ego with the other vehicles (only scenes whose expert turns or curves; both
axes labelled; a legend in every panel). The quickstart draws one per planner; ``geovla reproduce`` draws
it for its protocol (:mod:`geovla_core.reproduce.figures`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..scenes.frames import world_to_ego_poses
from ..types import Trajectory

CURVED_HEADING_RAD = np.radians(15.0)  # the expert's heading changes by at least this over its 4 s
CURVED_LATERAL_M = 2.0  # or it ends this far sideways: a curve or a turn, not a straight road


def is_turning_or_curved(expert: Trajectory) -> bool:
    """Whether the expert's plan turns or follows a curve (a turn command alone is not enough: on a straight
    road before the junction the plan is straight)."""
    poses = np.asarray(expert.poses)
    return bool(abs(float(poses[-1, 2])) >= CURVED_HEADING_RAD or abs(float(poses[-1, 1])) >= CURVED_LATERAL_M)


def curved_scene_indices(dataset: Any, indices: Sequence[int], k: int) -> list[int]:
    """Up to ``k`` of ``indices`` whose expert turns or curves, the strongest curves first."""
    scored = []
    for i in indices:
        scene = dataset.scene(i, load_image=False)
        if is_turning_or_curved(scene.expert):
            scored.append((-abs(float(scene.expert.poses[-1, 2])), i))
    return [i for _, i in sorted(scored)[:k]]


def pyplot_agg():
    """``matplotlib.pyplot`` on the file-only Agg backend (imported when a figure is drawn)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, out: Path) -> Path:
    """Lay ``fig`` out and write it to ``out``, complete or not at all (a hidden sibling renamed into place)."""
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.tmp.png")
    fig.savefig(tmp, dpi=90)
    pyplot_agg().close(fig)
    tmp.replace(out)
    return out


def _box(cx: float, cy: float, h: float, length: float, width: float) -> np.ndarray:
    c, s = np.cos(h), np.sin(h)
    dx = np.array([1, 1, -1, -1, 1]) * length / 2
    dy = np.array([1, -1, -1, 1, 1]) * width / 2
    return np.column_stack([cx + c * dx - s * dy, cy + s * dx + c * dy])


def draw_agents(ax, scene: Any, view: float = 60.0) -> int:
    """The other agents' boxes at the scene time within ``view`` m, in the ego frame (x forward up, y left
    drawn leftwards)."""
    a = scene.agents
    drawn = 0
    if not a.num_agents:
        return 0
    local = world_to_ego_poses(a.poses[:1], scene.ego_pose)[0]
    for j in range(a.num_agents):
        if not a.valid[0, j] or abs(local[j, 1]) > view / 2 + 3 or not -view / 6 - 3 < local[j, 0] < view + 3:
            continue
        b = _box(local[j, 0], local[j, 1], local[j, 2], a.sizes[j, 0], a.sizes[j, 1])
        ax.fill(-b[:, 1], b[:, 0], color="#ffae42", alpha=0.95, lw=0.5, ec="black",
                label="other vehicles" if drawn == 0 else None)
        drawn += 1
    return drawn


def draw_qualitative(dataset: Any, tokens: Sequence[str], methods: Mapping[str, Mapping[str, Any]], out: Path,
                     title: str = "") -> Path | None:
    """One row per scene: the front image, then the bird's-eye map with the other vehicles, the expert and
    each method's trajectory (``methods[name][token]`` = poses). Every panel has both axes labelled and
    its own legend."""
    plt = pyplot_agg()

    from ..scenes.bev import draw_map_ego

    wanted, rows_by = set(tokens), {}
    for i in range(len(dataset)):
        t = dataset.scene(i, load_image=False).token
        if t in wanted:
            rows_by[t] = i
            if len(rows_by) == len(wanted):
                break
    rows = [rows_by[t] for t in tokens if t in rows_by]
    if not rows:
        return None
    colours = ["#1f77b4", "#d62728", "#9467bd", "#8c564b"]
    fig, axes = plt.subplots(len(rows), 2, figsize=(10, 4.4 * len(rows)), squeeze=False,
                             gridspec_kw={"width_ratios": [1.5, 1]})
    for r, i in enumerate(rows):
        scene = dataset.scene(i)
        ax_img, ax = axes[r]
        ax_img.imshow(scene.image, interpolation="nearest", extent=(0, scene.image.shape[1], scene.image.shape[0], 0))
        ax_img.set_title(f"{scene.map_ref.name}: command {scene.command.name.lower()}, {scene.scenario}", fontsize=9)
        ax_img.set_xlabel("image column (px)", fontsize=8)
        ax_img.set_ylabel("image row (px)", fontsize=8)
        ax_img.tick_params(labelsize=7)
        ax_img.plot([], [], " ", label="front camera")
        ax_img.legend(loc="lower right", fontsize=7)
        trajs = {"expert": scene.expert.poses, **{m: np.asarray(p[scene.token]) for m, p in methods.items()
                                                  if scene.token in p}}
        reach = max(float(np.abs(np.asarray(t)[:, :2]).max()) for t in trajs.values())
        view = float(np.clip(1.4 * reach, 15.0, 60.0))
        draw_map_ego(ax, scene.load_map(), scene.ego_pose, view)
        draw_agents(ax, scene, view)
        for (name, poses), colour in zip(trajs.items(), ["#2ca02c", *colours]):
            xy = np.vstack([[0.0, 0.0], np.asarray(poses)[:, :2]])
            ax.plot(-xy[:, 1], xy[:, 0], "-o", color=colour, ms=3, lw=1.8, label=name)
        ax.set_xlim(-view / 2, view / 2)
        ax.set_ylim(-view / 6, view)
        ax.set_aspect("equal")
        ax.set_facecolor("#6d7f5c")
        ax.set_xlabel("lateral, right positive (m)", fontsize=8)
        ax.set_ylabel("forward (m)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(loc="lower right", fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(fig, out)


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


__all__ = ["curved_scene_indices", "draw_agents", "draw_qualitative", "draw_turning_figures", "is_turning_or_curved",
           "pyplot_agg", "save_figure", "turning_indices"]
