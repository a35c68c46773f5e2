"""``geovla scenes show``: the front image beside a bird's-eye view of the scene (ego frame)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .frames import EGO_LENGTH, EGO_WIDTH, REAR_AXLE_TO_CENTER, world_to_ego_points, world_to_ego_poses
from .layers import map_layers
from .scene import Scene

__all__ = ["draw_map_ego", "draw_scene"]


def _box(cx: float, cy: float, h: float, length: float, width: float) -> np.ndarray:
    c, s = np.cos(h), np.sin(h)
    dx = np.array([1, 1, -1, -1, 1]) * length / 2
    dy = np.array([1, -1, -1, 1, 1]) * width / 2
    return np.column_stack([cx + c * dx - s * dy, cy + s * dx + c * dy])


def draw_map_ego(ax, rmap, pose: np.ndarray, radius: float) -> None:
    """Lane surfaces and painted lines (solid, dashed) of ``rmap`` around ``pose``, in the ego frame
    (x forward drawn upwards, y left drawn leftwards)."""
    import shapely
    from shapely.geometry import Point

    disc = Point(pose[0], pose[1]).buffer(radius * 1.5)
    for i in np.sort(rmap.tree.query(disc, predicate="intersects")):
        lane = rmap.lanes[rmap.lane_ids[i]]
        for poly in shapely.get_parts(lane.polygon):
            xy = world_to_ego_points(np.asarray(poly.exterior.coords), pose)
            ax.fill(xy[:, 1] * -1, xy[:, 0], color="#5a5a60" if lane.drivable else "#b8b4ac", lw=0)
    layers = map_layers(rmap)
    for lines, style in ((layers.solid_lines, "-"), (layers.dashed_full, "--")):
        for line in lines:
            xy = world_to_ego_points(line, pose)
            if np.min(np.hypot(xy[:, 0], xy[:, 1])) < radius * 1.5:
                ax.plot(-xy[:, 1], xy[:, 0], style, color="white", lw=0.8)


def draw_scene(scene: Scene, out: str | Path, radius: float = 60.0) -> Path:
    """Save a PNG: left the front image, right the map, agents (now, and their next 5 s faintly), the
    ego box, its history (dots), the expert future (line) and the route, all in the ego frame."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rmap = scene.load_map()
    pose = scene.ego_pose
    fig, (ax_img, ax) = plt.subplots(1, 2, figsize=(13, 5.5), gridspec_kw={"width_ratios": [1.4, 1]})
    if scene.image is not None:
        ax_img.imshow(scene.image, interpolation="nearest")
    ax_img.set_title(f"front camera  |  command: {scene.command.name.lower()}  |  {scene.scenario}")
    ax_img.axis("off")

    draw_map_ego(ax, rmap, pose, radius)
    if scene.route is not None:
        r = world_to_ego_points(scene.route.centerline, pose)
        ax.plot(-r[:, 1], r[:, 0], ":", color="#58c0ff", lw=1.5, label="route")
    a = scene.agents
    if a.num_agents:
        local = world_to_ego_poses(a.poses, pose)
        for j in range(a.num_agents):
            ok = a.valid[:, j]
            if not ok.any():
                continue
            ax.plot(-local[ok, j, 1], local[ok, j, 0], "-", color="#ffae42", lw=0.6, alpha=0.5)
            if ok[0]:
                b = _box(local[0, j, 0], local[0, j, 1], local[0, j, 2], a.sizes[j, 0], a.sizes[j, 1])
                ax.fill(-b[:, 1], b[:, 0], color="#ffae42", alpha=0.9)
    eb = _box(REAR_AXLE_TO_CENTER, 0.0, 0.0, EGO_LENGTH, EGO_WIDTH)
    ax.fill(-eb[:, 1], eb[:, 0], color="#3dd17a")
    ax.plot(-scene.history[:, 1], scene.history[:, 0], "o", color="#1b7a43", ms=4, label="history")
    fut = scene.expert.with_anchor()
    ax.plot(-fut[:, 1], fut[:, 0], "-o", color="#e0245e", ms=3, lw=1.5, label="expert")
    ax.set_xlim(-radius / 2, radius / 2)
    ax.set_ylim(-radius / 4, radius)
    ax.set_aspect("equal")
    ax.set_facecolor("#6d7f5c")
    ax.set_xlabel("left  <-  y (m)  ->  right")
    ax.set_ylabel("x forward (m)")
    ax.set_title(f"{scene.token} on {scene.map_ref.name} ({scene.kind})")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
