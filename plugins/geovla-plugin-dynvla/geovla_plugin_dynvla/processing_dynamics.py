"""Training targets of DynVLA's dynamics tokens: bird's-eye occupancy frames and the ego action between them.

``dynamics_frames(scene)`` rasterises, in the ego frame of the scene's current pose, the other agents'
boxes (channel 0) and the ego vehicle's box (channel 1) at ``seconds`` after now (default 0, 1, 2 s: two
transitions, as DynVLA's 2 x (4 ego + 4 environment) tokens), from the scene's agent tracks (0-5 s) and the
expert future. ``ego_actions(scene)`` is the ego displacement (dx, dy, dheading) of each transition in the
frame of its first pose: the ground truth that regularises the ego codebook. Future frames are training
targets only; at inference the planner sees the camera, history, ego state and command.
"""

from __future__ import annotations

import numpy as np

from geovla_core import ValidationError
from geovla_core.scenes.frames import EGO_FRONT_LENGTH, EGO_REAR_LENGTH, EGO_WIDTH, world_to_ego_poses

#: the grid: x (forward) from -8 m to 40 m, y (left) from -24 m to 24 m
GRID_X, GRID_Y = (-8.0, 40.0), (-24.0, 24.0)


def _raster(boxes: np.ndarray, size: int) -> np.ndarray:
    """Occupancy ``(size, size)`` of boxes ``(M, 5)`` = (cx, cy, heading, length, width) in the ego frame."""
    xs = GRID_X[0] + (np.arange(size) + 0.5) * (GRID_X[1] - GRID_X[0]) / size
    ys = GRID_Y[0] + (np.arange(size) + 0.5) * (GRID_Y[1] - GRID_Y[0]) / size
    px, py = np.meshgrid(xs, ys, indexing="ij")  # rows: x, columns: y
    out = np.zeros((size, size), dtype=np.float32)
    for cx, cy, h, length, width in boxes:
        dx, dy = px - cx, py - cy
        lon = dx * np.cos(h) + dy * np.sin(h)
        lat = -dx * np.sin(h) + dy * np.cos(h)
        out[(np.abs(lon) <= length / 2) & (np.abs(lat) <= width / 2)] = 1.0
    return out


def _ego_pose_at(scene, seconds: float) -> np.ndarray:
    """Ego rear-axle pose in the current ego frame ``seconds`` from now (the expert future; 0 = origin)."""
    if seconds == 0:
        return np.zeros(3)
    k = int(round(seconds / scene.expert.interval_s)) - 1
    if not 0 <= k < scene.expert.num_poses:
        raise ValidationError(f"scene {scene.token}: no expert pose {seconds} s ahead")
    return np.asarray(scene.expert.poses[k], dtype=np.float64)


def dynamics_frames(scene, seconds: tuple[float, ...] = (0.0, 1.0, 2.0), size: int = 32) -> np.ndarray:
    """``(len(seconds), 2, size, size)`` occupancy frames (agents, ego) in the current ego frame."""
    tracks = scene.agents
    frames = np.zeros((len(seconds), 2, size, size), dtype=np.float32)
    centre = (EGO_FRONT_LENGTH - EGO_REAR_LENGTH) / 2  # rear axle -> box centre
    for f, s in enumerate(seconds):
        i = int(round(s / tracks.interval_s))
        if tracks.num_agents:
            if i >= tracks.num_frames:
                raise ValidationError(f"scene {scene.token}: agent tracks end before {s} s")
            poses = world_to_ego_poses(tracks.poses[i], scene.ego_pose)
            keep = tracks.valid[i]
            boxes = np.column_stack([poses[keep], tracks.sizes[keep]])
            frames[f, 0] = _raster(boxes, size)
        ego = _ego_pose_at(scene, s)
        c = ego[:2] + centre * np.array([np.cos(ego[2]), np.sin(ego[2])])
        frames[f, 1] = _raster(np.array([[c[0], c[1], ego[2], EGO_FRONT_LENGTH + EGO_REAR_LENGTH, EGO_WIDTH]]), size)
    return frames


def ego_actions(scene, seconds: tuple[float, ...] = (0.0, 1.0, 2.0)) -> np.ndarray:
    """``(len(seconds) - 1, 3)`` ego displacement of each transition, in the frame of its first pose."""
    poses = np.stack([_ego_pose_at(scene, s) for s in seconds])
    return np.stack([world_to_ego_poses(poses[k + 1][None], poses[k])[0] for k in range(len(seconds) - 1)])
