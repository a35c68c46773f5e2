"""A NAVSIM v1.1 agent that runs any registered geovla planner (needs navsim; import it only there).

Hydra selects it with ``agent=geovla`` (``config/agent/geovla.yaml``)::

    python $NAVSIM_DEVKIT_ROOT/navsim/planning/script/run_pdm_score.py agent=geovla \
        agent.planner_path=/path/to/saved_planner \
        'hydra.searchpath=[pkg://navsim.planning.script.config.common,pkg://geovla_adapter_navsim.config]'

The planner sees what it sees in geovla: the current CAM_F0 frame (and the earlier CAM_F0 frames of a planner
declaring them in its ``input_frames``, DynVLA's t - 1 s), the 4 history poses, the current ego
velocity / acceleration and the driving command (:func:`.conversions.agent_input_to_planning_input`); its
trajectory is resampled to the agent's ``trajectory_sampling`` if it uses another one. Trained with geovla's
recipe, not with NAVSIM's training loop (``forward`` / feature builders are not provided).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from navsim.agents.abstract_agent import AbstractAgent
from navsim.common.dataclasses import AgentInput, SensorConfig, Trajectory
from nuplan.planning.simulation.trajectory.trajectory_sampling import TrajectorySampling

from geovla_core import GeovlaError, InvalidPlan, input_frames

from .conversions import agent_input_to_planning_input, camera_frame_indices, resample_trajectory, sensor_config_fields
from .planners import load_saved_planner, saved_planner_name


class GeovlaAgent(AbstractAgent):
    """``planner_path``: a folder saved by ``planner.save_pretrained`` / ``geovla finetune``; ``planner_name``
    overrides the registered name recorded there; ``camera_frames``: history indices whose CAM_F0 to load
    (default: the frames the planner reads, its ``input_frames``: the current one, index 3 of 4, and for
    DynVLA with ``past_frame`` also index 1, t - 1 s)."""

    requires_scene = False

    def __init__(self, planner_path: str, planner_name: str | None = None,
                 trajectory_sampling: TrajectorySampling | None = None,
                 camera_frames: Sequence[int] | None = None, device: str = "cpu"):
        super().__init__(requires_scene=False)
        self._planner_path = str(planner_path)
        self._planner_name = planner_name
        self._trajectory_sampling = trajectory_sampling or TrajectorySampling(time_horizon=4, interval_length=0.5)
        self._camera_frames = None if camera_frames is None else tuple(int(f) for f in camera_frames)
        self._device = device
        self._planner: Any = None

    def name(self) -> str:
        return f"geovla_{self._planner_name or saved_planner_name(self._planner_path)}"

    def initialize(self) -> None:
        """Loads the saved planner (called once per worker by NAVSIM)."""
        self._planner = load_saved_planner(self._planner_path, self._planner_name, self._device)

    def get_sensor_config(self) -> SensorConfig:
        frames = self._camera_frames
        if frames is None:  # the frames the planner reads (loading it here: NAVSIM asks before planning)
            if self._planner is None:
                self.initialize()
            frames = camera_frame_indices(input_frames(self._planner))
        return SensorConfig(**sensor_config_fields(frames))

    def compute_trajectory(self, agent_input: AgentInput) -> Trajectory:
        if self._planner is None:
            self.initialize()
        try:
            planned = self._planner.plan(agent_input_to_planning_input(agent_input, frames=input_frames(self._planner)))
            if isinstance(planned, InvalidPlan):  # NAVSIM counts a token whose agent raised as failed (invalid)
                raise GeovlaError(f"invalid plan ({planned.reason})")
            poses = resample_trajectory(planned, self._trajectory_sampling.num_poses,
                                        self._trajectory_sampling.interval_length)
        except GeovlaError as exc:
            raise RuntimeError(f"geovla agent ({self._planner_path}): {exc}") from None
        return Trajectory(np.asarray(poses, dtype=np.float32), self._trajectory_sampling)

    def forward(self, features: Any) -> Any:  # pragma: no cover - NAVSIM's training loop is not used
        raise NotImplementedError("train geovla planners with geovla (geovla pretrain / finetune), not NAVSIM")

    def get_feature_builders(self) -> list:
        raise NotImplementedError("the geovla agent plans from AgentInput directly (compute_trajectory)")

    def get_target_builders(self) -> list:
        raise NotImplementedError("train geovla planners with geovla (geovla pretrain / finetune), not NAVSIM")
