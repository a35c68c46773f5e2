"""Figures: the paper's qualitative figure (turning and curved scenes, expert / baseline / Geo-VLA on the
bird's-eye map with the other vehicles) and the forest plot of every row minus its baseline."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..scenes.frames import world_to_ego_points, world_to_ego_poses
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


def _pyplot():
    """``matplotlib.pyplot`` on the file-only Agg backend (imported when a figure is drawn)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, out: Path) -> Path:
    """Lay ``fig`` out and write it to ``out``, complete or not at all (a hidden sibling renamed into place)."""
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.tmp.png")
    fig.savefig(tmp, dpi=90)
    _pyplot().close(fig)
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
    plt = _pyplot()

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
    return _save(fig, out)


def draw_differences(rows: Sequence[Mapping[str, Any]], out: Path, title: str) -> Path | None:
    """Forest plot: each row's PDMS minus its baseline with the 95 % interval, one marker per held-out set."""
    plt = _pyplot()
    items = [r for r in rows if r.get("pdms_minus_baseline")]
    if not items:
        return None
    fig, ax = plt.subplots(figsize=(7, 0.5 * len(items) + 1.5))
    for y, r in enumerate(items):
        d = r["pdms_minus_baseline"]
        colour = {"same_map": "#1f77b4", "held_out_maps": "#d62728"}.get(r.get("set"), "black")
        ax.errorbar(100 * d["mean"], y, xerr=[[100 * (d["mean"] - d["ci95"][0])], [100 * (d["ci95"][1] - d["mean"])]],
                    fmt="o", color=colour, capsize=3, label=r.get("set_title"))
    ax.axvline(0, color="gray", lw=1)
    ax.set_yticks(range(len(items)))
    ax.set_yticklabels([f"{r['planner']}: {r['row']}" for r in items], fontsize=8)
    ax.set_xlabel("PDMS minus baseline (points, 95% paired bootstrap CI over scenes and seeds)", fontsize=8)
    ax.set_ylabel("row", fontsize=8)
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    ax.legend(uniq.values(), uniq.keys(), fontsize=7, loc="best")
    ax.set_title(title, fontsize=9)
    return _save(fig, out)


__all__ = ["curved_scene_indices", "draw_agents", "draw_differences", "draw_qualitative", "is_turning_or_curved",
           "world_to_ego_points"]
