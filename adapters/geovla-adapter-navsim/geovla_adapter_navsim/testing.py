"""Test helpers for code that talks to NAVSIM without NAVSIM installed (not used at run time).

- :class:`AgentInput` / :class:`EgoStatus` / :class:`Cameras` / :class:`Camera`: the fields of
  ``navsim.common.dataclasses`` at NAVSIM v1.1 (commit 0811876c) that an agent reads, and
  :func:`fake_agent_input`, which fills them the way ``AgentInput.from_scene_dict_list`` does (poses in the
  current rear-axle frame as float32, velocity / acceleration float32, the command one-hot, the image on the
  frames the sensor config loads).
- :func:`standin_navsim_modules`: module objects standing in for the names ``geovla_adapter_navsim.agent``
  imports (``AbstractAgent``, ``SensorConfig``, ``Trajectory``, nuPlan's ``TrajectorySampling``) with NAVSIM
  v1.1's signatures, to put into ``sys.modules`` in a test (``monkeypatch.setitem``). They are not NAVSIM:
  with NAVSIM installed, run ``tests/test_navsim_integration.py`` (see the README).
"""

from __future__ import annotations

import abc
import dataclasses
import types
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .conversions import relative_poses


@dataclass
class Camera:
    image: Any = None


@dataclass
class Cameras:
    cam_f0: Camera = field(default_factory=Camera)
    cam_l0: Camera = field(default_factory=Camera)


@dataclass
class EgoStatus:
    ego_pose: np.ndarray
    ego_velocity: np.ndarray
    ego_acceleration: np.ndarray
    driving_command: np.ndarray
    in_global_frame: bool = False


@dataclass
class AgentInput:
    ego_statuses: list
    cameras: list
    lidars: list


def fake_agent_input(global_poses: np.ndarray, command: int = 1, image: np.ndarray | None = None,
                     in_global_frame: bool = False, earlier_images: dict[int, np.ndarray] | None = None) -> AgentInput:
    """As ``AgentInput.from_scene_dict_list``: poses to the current frame, float32; the image on the last frame
    (and ``earlier_images``: history index -> CAM_F0 image of an earlier frame)."""
    local = relative_poses(global_poses[-1], global_poses)
    statuses = []
    for i, pose in enumerate(global_poses):
        one_hot = np.zeros(4, dtype=np.int64)
        one_hot[command] = 1
        statuses.append(EgoStatus(ego_pose=pose.copy() if in_global_frame else local[i].astype(np.float32),
                                  ego_velocity=np.array([5.0 + i, 0.25], dtype=np.float32),
                                  ego_acceleration=np.array([0.5, -0.125], dtype=np.float32),
                                  driving_command=one_hot, in_global_frame=in_global_frame))
    cams = [Cameras() for _ in global_poses]
    cams[-1].cam_f0.image = image if image is not None else np.full((8, 16, 3), 77, dtype=np.uint8)
    for k, img in (earlier_images or {}).items():
        cams[k].cam_f0.image = img
    return AgentInput(statuses, cams, [None] * len(global_poses))

#: 4 world-frame poses (x, y, heading) at 2 Hz of a car driving north-east, UTM-sized coordinates
WORLD = np.array([[331000.0, 4689000.0, 0.70], [331003.1, 4689003.0, 0.74], [331006.0, 4689006.3, 0.79],
                  [331008.8, 4689009.8, 0.85]])

def standin_navsim_modules() -> dict[str, types.ModuleType]:
    import torch

    @dataclasses.dataclass
    class TrajectorySampling:
        num_poses: int | None = None
        time_horizon: float | None = None
        interval_length: float | None = None

        def __post_init__(self):
            if self.num_poses is None:
                self.num_poses = int(round(self.time_horizon / self.interval_length))
            if self.time_horizon is None:
                self.time_horizon = self.num_poses * self.interval_length
            if self.interval_length is None:
                self.interval_length = self.time_horizon / self.num_poses

    @dataclasses.dataclass
    class SensorConfig:
        cam_f0: Any
        cam_l0: Any
        cam_l1: Any
        cam_l2: Any
        cam_r0: Any
        cam_r1: Any
        cam_r2: Any
        cam_b0: Any
        lidar_pc: Any

    @dataclasses.dataclass
    class Trajectory:
        poses: np.ndarray
        trajectory_sampling: TrajectorySampling = dataclasses.field(
            default_factory=lambda: TrajectorySampling(time_horizon=4, interval_length=0.5))

        def __post_init__(self):
            assert self.poses.ndim == 2 and self.poses.shape == (self.trajectory_sampling.num_poses, 3)

    class AbstractAgent(torch.nn.Module, abc.ABC):
        def __init__(self, requires_scene: bool = False):
            super().__init__()
            self.requires_scene = requires_scene

        @abc.abstractmethod
        def name(self) -> str: ...

        @abc.abstractmethod
        def get_sensor_config(self): ...

        @abc.abstractmethod
        def initialize(self) -> None: ...

    mods = {n: types.ModuleType(n) for n in (
        "navsim", "navsim.agents", "navsim.agents.abstract_agent", "navsim.common", "navsim.common.dataclasses",
        "nuplan", "nuplan.planning", "nuplan.planning.simulation", "nuplan.planning.simulation.trajectory",
        "nuplan.planning.simulation.trajectory.trajectory_sampling")}
    mods["navsim.agents.abstract_agent"].AbstractAgent = AbstractAgent
    dc = mods["navsim.common.dataclasses"]
    dc.AgentInput, dc.SensorConfig, dc.Trajectory = object, SensorConfig, Trajectory
    mods["nuplan.planning.simulation.trajectory.trajectory_sampling"].TrajectorySampling = TrajectorySampling
    return mods
