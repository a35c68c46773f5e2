"""Earlier front-camera frames of a scene, for planners that read them (a planner's ``input_frames``).

DynVLA's VLM reads the front image 1 s before the scene time as well as the current one. A scene stores what
that frame needs: the ego's history poses and the other agents at the history times (``Scene.past_agents``);
:func:`render_front_at` draws it with the same renderer and camera as the scene's current image
(:func:`geovla_core.scenes.render.render_front`). :func:`with_input_frames` adds the frames a planner reads to
its :class:`~geovla_core.PlanningInput`; the data pipelines call it only for a planner that declares earlier
frames, so a planner reading the current image alone never pays for a render.

A scene without past agent states (a dataset built before they were stored) has no earlier frame to draw:
that is a one-line error (DynVLA always has its earlier camera frame; there is no substitute to fall back on).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from geovla_core.errors import ValidationError
from geovla_core.types import CURRENT_FRAME, PlanningInput, check_input_frames, same_frame_time

from .camera import Camera, CameraConfig
from .frames import world_to_ego_poses
from .render import Boxes, render_front

__all__ = ["render_front_at", "with_input_frames"]


@lru_cache(maxsize=8)
def _camera(config: CameraConfig) -> Camera:
    return Camera(config)  # the ground grid is computed once per camera


def render_front_at(scene, seconds: float, camera: CameraConfig | None = None) -> np.ndarray:
    """The ``(H, W, 3)`` uint8 front view ``seconds`` from the scene time: the ego at its pose then (a history
    pose for ``seconds <= 0``) and the agents' boxes then (``Scene.past_agents`` for the past)."""
    ego = scene.ego_pose_at(seconds)
    poses, sizes, types = scene.agents_at(seconds)
    boxes = None
    if len(types):
        local = world_to_ego_poses(poses, ego).reshape(-1, 3)
        boxes = Boxes.from_agents(local[:, :2], local[:, 2], sizes[:, 0], sizes[:, 1], types)
    return render_front(scene.load_map(), ego, boxes, _camera(camera or CameraConfig()))


def with_input_frames(inp: PlanningInput, scene, frames: Sequence[float], camera: CameraConfig | None = None,
                      who: str = "the planner") -> PlanningInput:
    """``inp`` carrying the earlier frames of ``frames`` it lacks, rendered from ``scene`` with ``camera`` at
    the current image's size; ``inp`` itself when ``frames`` is the current image only."""
    frames = check_input_frames(frames, who)
    if frames == CURRENT_FRAME:
        return inp
    h, w = inp.image.shape[:2]
    cam = dataclasses.replace(camera or CameraConfig(), height=int(h), width=int(w))
    have = dict(zip(inp.past_times_s, inp.past_images))
    for t in frames[:-1]:
        if any(same_frame_time(t, s) for s in have):
            continue
        try:
            have[t] = render_front_at(scene, t, cam)
        except ValidationError as exc:
            raise ValidationError(f"{who} reads the front image at {t:+g} s, rendered from the scene's past agents "
                                  f"and ego history: {exc}") from None
    times = sorted(have)
    return dataclasses.replace(inp, past_images=tuple(have[t] for t in times), past_times_s=tuple(times))
