"""The NAVSIM agent class, run against a stand-in for NAVSIM's interface, with a real saved geovla planner.

navsim is not installable here, so ``geovla_adapter_navsim.testing.standin_navsim_modules`` builds the few names ``geovla_adapter_navsim.agent``
imports, with the signatures of NAVSIM v1.1 (commit 0811876): ``AbstractAgent(torch.nn.Module, ABC)`` with
``__init__(requires_scene=False)`` and abstract ``name`` / ``get_sensor_config`` / ``initialize``;
``SensorConfig`` (9 sensor fields); ``Trajectory(poses, trajectory_sampling)`` asserting the pose count; nuPlan's
``TrajectorySampling``. With NAVSIM installed, ``test_navsim_integration.py`` runs the same agent on NAVSIM's own
classes (see the adapter README).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from geovla_core import get_registry
from geovla_core.testing import TINY_FAMILY, planning_dataset, registered_backbone_family

from geovla_adapter_navsim.testing import WORLD, fake_agent_input, standin_navsim_modules

TINY_DYNVLA = dict(d_model=32, num_layers=1, num_heads=2, ffn_dim=64, vocab_size=700, max_coefficient=300)


@pytest.fixture
def agent_module(monkeypatch):
    for name, module in standin_navsim_modules().items():
        monkeypatch.setitem(sys.modules, name, module)
    monkeypatch.delitem(sys.modules, "geovla_adapter_navsim.agent", raising=False)
    import geovla_adapter_navsim.agent as agent

    yield agent
    sys.modules.pop("geovla_adapter_navsim.agent", None)  # never leave the stand-in-based class behind


@pytest.fixture
def saved_planner(tmp_path: Path):
    with registered_backbone_family():
        torch.manual_seed(0)
        planner = get_registry("planner").get("dynvla")({"backbone": TINY_FAMILY, **TINY_DYNVLA})
        planner.save_pretrained(tmp_path / "planner")
        yield planner, tmp_path / "planner"


def test_agent_runs_the_saved_planner_like_geovla(agent_module, saved_planner):
    planner, path = saved_planner
    agent = agent_module.GeovlaAgent(str(path))
    assert agent.requires_scene is False and agent.name() == "geovla_dynvla"
    cfg = agent.get_sensor_config()
    assert cfg.cam_f0 == [3] and cfg.lidar_pc is False and cfg.cam_b0 is False
    agent.initialize()
    image = planning_dataset(1, seed=3)[0][0].image  # an image the tiny backbone accepts
    ai = fake_agent_input(WORLD, command=2, image=image)
    traj = agent.compute_trajectory(ai)
    assert traj.poses.dtype == np.float32 and traj.poses.shape == (8, 3)
    assert traj.trajectory_sampling.interval_length == 0.5
    # the same plan geovla itself makes from the converted input
    from geovla_adapter_navsim.conversions import agent_input_to_planning_input

    want = planner.eval().plan(agent_input_to_planning_input(ai)).poses
    np.testing.assert_allclose(traj.poses, want.astype(np.float32), atol=1e-6)


def test_agent_loads_and_feeds_the_earlier_frame_a_planner_reads(agent_module, tmp_path: Path):
    with registered_backbone_family():
        torch.manual_seed(0)
        planner = get_registry("planner").get("dynvla")({"backbone": TINY_FAMILY, **TINY_DYNVLA, "past_frame": True})
        planner.save_pretrained(tmp_path / "planner")
        agent = agent_module.GeovlaAgent(str(tmp_path / "planner"))
        assert agent.get_sensor_config().cam_f0 == [1, 3]  # t - 1 s and t, from the planner's input_frames
        image = planning_dataset(1, seed=3)[0][0].image
        earlier = planning_dataset(1, seed=4)[0][0].image
        ai = fake_agent_input(WORLD, command=1, image=image, earlier_images={1: earlier})
        traj = agent.compute_trajectory(ai)
        from geovla_adapter_navsim.conversions import agent_input_to_planning_input

        x = agent_input_to_planning_input(ai, frames=(-1.0, 0.0))
        assert (x.past_images[0] == earlier).all()
        np.testing.assert_allclose(traj.poses, planner.eval().plan(x).poses.astype(np.float32), atol=1e-6)
        with pytest.raises(RuntimeError, match=r"cameras\[1\].cam_f0.image is empty"):
            agent.compute_trajectory(fake_agent_input(WORLD, command=1, image=image))


def test_agent_errors(agent_module, tmp_path: Path):
    agent = agent_module.GeovlaAgent(str(tmp_path))
    with pytest.raises(Exception, match="not a saved geovla planner"):
        agent.initialize()


def test_hydra_yaml_targets_the_agent(agent_module):
    import inspect

    from omegaconf import OmegaConf

    cfg = OmegaConf.to_container(OmegaConf.load(Path(agent_module.__file__).parent / "config" / "agent" / "geovla.yaml"))
    assert cfg["_target_"] == "geovla_adapter_navsim.agent.GeovlaAgent"
    assert cfg["trajectory_sampling"] == {
        "_target_": "nuplan.planning.simulation.trajectory.trajectory_sampling.TrajectorySampling",
        "_convert_": "all", "time_horizon": 4, "interval_length": 0.5}
    params = set(inspect.signature(agent_module.GeovlaAgent.__init__).parameters) - {"self"}
    assert {k for k in cfg if not k.startswith("_")} == params
