"""With NAVSIM v1.1 installed: the agent on NAVSIM's own classes, instantiated from the Hydra YAML, and a
submission pickled with NAVSIM's classes read back without them.

Skipped where navsim is not importable (it is not on PyPI). A NAVSIM user runs it from the repository root
in the environment where NAVSIM v1.1 and nuplan-devkit v1.2 are installed::

    pip install -e adapters/geovla-adapter-navsim -e plugins/geovla-plugin-dynvla
    python -m pytest adapters/geovla-adapter-navsim/tests/test_navsim_integration.py -v
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

navsim = pytest.importorskip("navsim", reason="needs NAVSIM v1.1 and nuplan-devkit installed (see the README)")
torch = pytest.importorskip("torch")

from geovla_core import get_registry  # noqa: E402
from geovla_core.testing import TINY_FAMILY, planning_dataset, registered_backbone_family  # noqa: E402

from geovla_adapter_navsim.testing import WORLD  # noqa: E402
from geovla_adapter_navsim.conversions import relative_poses  # noqa: E402

TINY_DYNVLA = dict(d_model=32, num_layers=1, num_heads=2, ffn_dim=64, vocab_size=700, max_coefficient=300)
YAML = Path(__file__).resolve().parents[1] / "geovla_adapter_navsim" / "config" / "agent" / "geovla.yaml"


def _agent_input(image: np.ndarray):
    from navsim.common.dataclasses import AgentInput, Camera, Cameras, EgoStatus, Lidar

    local = relative_poses(WORLD[-1], WORLD)
    statuses = [EgoStatus(ego_pose=local[i].astype(np.float32), ego_velocity=np.array([6.0, 0.0], np.float32),
                          ego_acceleration=np.zeros(2, np.float32), driving_command=np.array([0, 1, 0, 0]))
                for i in range(4)]
    cams = [Cameras(*[Camera() for _ in range(8)]) for _ in range(4)]
    cams[-1].cam_f0 = Camera(image=image)
    return AgentInput(statuses, cams, [Lidar() for _ in range(4)])


def test_agent_from_the_hydra_yaml_on_navsims_classes(tmp_path: Path):
    from hydra.utils import instantiate
    from navsim.agents.abstract_agent import AbstractAgent
    from navsim.common.dataclasses import SensorConfig, Trajectory
    from omegaconf import OmegaConf

    from geovla_adapter_navsim.submission import read_submission, write_submission

    with registered_backbone_family():
        planner = get_registry("planner").get("dynvla")({"backbone": TINY_FAMILY, **TINY_DYNVLA})
        planner.save_pretrained(tmp_path / "planner")
        cfg = OmegaConf.load(YAML)
        cfg.planner_path = str(tmp_path / "planner")
        agent = instantiate(cfg)
        assert isinstance(agent, AbstractAgent) and isinstance(agent.get_sensor_config(), SensorConfig)
        agent.initialize()
        traj = agent.compute_trajectory(_agent_input(planning_dataset(1, seed=3)[0][0].image))
    assert isinstance(traj, Trajectory) and traj.poses.shape == (8, 3)
    out = write_submission({"tok": traj.poses}, tmp_path / "submission.pkl", navsim_objects=True)
    assert np.allclose(read_submission(out)["tok"].poses, traj.poses)
