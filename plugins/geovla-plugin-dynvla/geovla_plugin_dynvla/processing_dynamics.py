"""Training data of DynVLA's dynamics tokens: front-camera frames, bird's-eye maps and the ego action between them.

DynVLA's dynamics tokenizer reads adjacent image observations ``(I_t, I_t+1)`` and reconstructs the future
image and bird's-eye map conditioned on the current ones. geovla renders every frame from what a scene
stores, with the core's front-camera renderer (:func:`geovla_core.scenes.render.render_front`):

- :func:`front_frame` ``(scene, s)``: the front view ``s`` seconds from the scene time, the ego at its pose
  then (history for ``s <= 0``, the expert future for ``s > 0``) and the agents' boxes then (the 0-5 s agent
  tracks, or ``Scene.past_agents`` for the past: ``s = -1`` is DynVLA's earlier frame);
- :func:`bev_frame` ``(scene, s)``: a ``(2, S, S)`` bird's-eye map in the ego frame of that time, channel 0
  the drivable area of the map, channel 1 the agents' boxes (x forward -8..40 m, y left -24..24 m);
- :func:`ego_actions`: the ego displacement ``(dx, dy, dheading)`` of each transition, in the frame of its
  first pose (the ground truth that regularises the ego codebook).

Frames after the scene time are training targets only; planning reads none of them (the planner's input is
the camera image, history, ego state and command).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Iterable, Sequence

import numpy as np

from geovla_core import ValidationError
from geovla_core.scenes.camera import Camera, CameraConfig
from geovla_core.scenes.frames import world_to_ego_poses
from geovla_core.scenes.layers import map_layers
from geovla_core.scenes.render import Boxes, render_front

#: the bird's-eye grid: x (forward) from -8 m to 40 m, y (left) from -24 m to 24 m
GRID_X, GRID_Y = (-8.0, 40.0), (-24.0, 24.0)
#: DynVLA's two transitions 1 s apart: frames at 0, 1 and 2 s
DEFAULT_SECONDS = (0.0, 1.0, 2.0)


@lru_cache(maxsize=8)
def _camera(height: int, width: int) -> Camera:
    return Camera(CameraConfig(height=height, width=width))  # the ground grid is computed once per size


@lru_cache(maxsize=4)
def _grid(size: int) -> np.ndarray:
    """Cell centres ``(size * size, 2)`` of the bird's-eye grid in the ego frame (rows: x, columns: y)."""
    xs = GRID_X[0] + (np.arange(size) + 0.5) * (GRID_X[1] - GRID_X[0]) / size
    ys = GRID_Y[0] + (np.arange(size) + 0.5) * (GRID_Y[1] - GRID_Y[0]) / size
    px, py = np.meshgrid(xs, ys, indexing="ij")
    return np.column_stack([px.ravel(), py.ravel()])


def _local_agents(scene, seconds: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
    """Ego world pose and the agents ``(poses (M, 3), sizes (M, 2), types)`` in that ego's frame at ``seconds``."""
    ego = scene.ego_pose_at(seconds)
    poses, sizes, types = scene.agents_at(seconds)
    return ego, world_to_ego_poses(poses, ego).reshape(-1, 3), sizes, types


def front_frame(scene, seconds: float, size: tuple[int, int] = (32, 64)) -> np.ndarray:
    """The ``(H, W, 3)`` uint8 front-camera frame ``seconds`` from the scene time (``size`` = (H, W))."""
    ego, local, sizes, types = _local_agents(scene, seconds)
    boxes = Boxes.from_agents(local[:, :2], local[:, 2], sizes[:, 0], sizes[:, 1], types) if len(types) else None
    return render_front(scene.load_map(), ego, boxes, _camera(int(size[0]), int(size[1])))


def past_front_frame(scene, size: tuple[int, int] = (32, 64)) -> np.ndarray:
    """DynVLA's earlier input frame: the front camera 1 s before the scene time (needs ``Scene.past_agents``)."""
    return front_frame(scene, -1.0, size)


def bev_frame(scene, seconds: float, size: int = 32) -> np.ndarray:
    """``(2, size, size)`` float32: drivable area and agent boxes in the ego frame at ``seconds``."""
    ego, local, sizes, _ = _local_agents(scene, seconds)
    g = _grid(size)
    out = np.zeros((2, size * size), dtype=np.float32)
    c, s = np.cos(ego[2]), np.sin(ego[2])
    world = np.column_stack([ego[0] + c * g[:, 0] - s * g[:, 1], ego[1] + s * g[:, 0] + c * g[:, 1]])
    out[0] = map_layers(scene.load_map()).drivable.contains(world)
    for (cx, cy, h), (length, width) in zip(local, sizes):
        dx, dy = g[:, 0] - cx, g[:, 1] - cy
        lon = dx * np.cos(h) + dy * np.sin(h)
        lat = -dx * np.sin(h) + dy * np.cos(h)
        out[1, (np.abs(lon) <= length / 2) & (np.abs(lat) <= width / 2)] = 1.0
    return out.reshape(2, size, size)


def ego_actions(scene, seconds: Sequence[float] = DEFAULT_SECONDS) -> np.ndarray:
    """``(len(seconds) - 1, 3)`` ego displacement of each transition, in the frame of its first pose."""
    poses = np.stack([scene.ego_pose_at(s) for s in seconds])
    return np.stack([world_to_ego_poses(poses[k + 1][None], poses[k])[0] for k in range(len(seconds) - 1)])


def dynamics_targets(scenes: Iterable, seconds: Sequence[float] = DEFAULT_SECONDS, image_size: tuple[int, int] = (32, 64),
                     bev_size: int = 32) -> dict[str, np.ndarray]:
    """The tokenizer's training data for ``scenes``: ``images`` ``(N, T + 1, 3, H, W)`` float32 in [0, 1],
    ``bev`` ``(N, T + 1, 2, S, S)`` and ``actions`` ``(N, T, 3)`` (T = ``len(seconds) - 1`` transitions)."""
    images, bev, actions = [], [], []
    for scene in scenes:
        try:
            images.append(np.stack([front_frame(scene, s, image_size) for s in seconds]))
            bev.append(np.stack([bev_frame(scene, s, bev_size) for s in seconds]))
            actions.append(ego_actions(scene, seconds))
        except ValidationError as exc:
            raise ValidationError(f"dynvla dynamics targets: {exc}") from None
    return {"images": np.stack(images).transpose(0, 1, 4, 2, 3).astype(np.float32) / 255.0,
            "bev": np.stack(bev), "actions": np.stack(actions).astype(np.float32)}
