"""The RL stage on a toy Gaussian policy: advantages, the clipped loss, presets, that RL raises the reward
where it must, and that a killed run resumes to the same weights."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import nn

from geovla_core import ConfigError, ValidationError, VLAPlanner
from geovla_core.recipe.rl import PRESETS, clipped_pg_loss, group_advantages, load_rl_config, reinforce
from geovla_core.testing import TinyBackbone, planning_dataset


class GaussianPolicy(nn.Module):
    """Plans ~ N(mu(ego state), 0.5^2): the simplest decoder with samples and their log-probabilities."""

    num_poses, interval_s, std = 8, 0.5, 0.5

    def __init__(self) -> None:
        super().__init__()
        self.lin = nn.Linear(4, 24)

    def _mean(self, ego_state):
        return self.lin(ego_state.float()).view(-1, 8, 3)

    def predict(self, features, history, ego_state, command):
        return self._mean(ego_state)

    def loss(self, features, history, ego_state, command, target):
        return ((self._mean(ego_state) - target) ** 2).mean()

    def rl_sample(self, features, history, ego_state, command, group):
        mean = self._mean(ego_state).repeat_interleave(group, 0)
        a = mean + self.std * torch.randn_like(mean)
        return a, a

    def rl_log_prob(self, features, history, ego_state, command, actions):
        mean = self._mean(ego_state).repeat_interleave(actions.shape[0] // ego_state.shape[0], 0)
        logp = -((actions - mean) ** 2) / (2 * self.std ** 2) - math.log(self.std) - 0.5 * math.log(2 * math.pi)
        return logp.mean((1, 2))[:, None]


def _planner(seed=0):
    torch.manual_seed(seed)
    return VLAPlanner(TinyBackbone().eval(), GaussianPolicy())


DATA = planning_dataset(8, seed=0)
TARGETS = np.stack([t.poses for _, t in DATA])


def reward(indices, poses):  # closer to the expert is better, in [0, 1]
    return np.exp(-np.abs(poses - TARGETS[list(indices)]).mean((1, 2)) / 2)


def _cfg(**kw):
    return {"steps": 30, "scenes_per_step": 4, "group": 8, "device": "cpu", "progress": False,
            "optim": {"lr": 1e-1}, **kw}


def test_group_advantages_and_clipped_loss():
    r = torch.tensor([1.0, 2.0, 3.0, 5.0, 5.0, 5.0])
    adv = group_advantages(r, 3)
    torch.testing.assert_close(adv[:3], torch.tensor([-1.0, 0.0, 1.0]))
    assert adv[3:].abs().max() == 0  # an all-equal group teaches nothing
    logp = torch.tensor([0.0, math.log(2.0)])
    loss, frac = clipped_pg_loss(logp, torch.zeros(2), torch.tensor([1.0, 1.0]), 0.2)
    assert loss.item() == pytest.approx(-(1.0 + 1.2) / 2) and frac.item() == 0.5


def test_presets_and_config_errors():
    cfg = load_rl_config({"preset": "diffgrpo"})
    assert (cfg.group, cfg.clip, cfg.bc_weight, cfg.step_gamma, cfg.sample["std_floor"]) == (8, 0.2, 0.1, 0.6, 0.04)
    assert load_rl_config({"preset": "grpo"}).kl_weight == PRESETS["grpo"]["kl_weight"] == 1e-3
    assert load_rl_config({"preset": "diffgrpo", "bc_weight": 0.5}).bc_weight == 0.5  # explicit beats the preset
    with pytest.raises(ConfigError, match="group"):
        load_rl_config({"group": 1})
    with pytest.raises(ConfigError, match="preset"):
        load_rl_config({"preset": "ppo"})


def test_rl_raises_the_mean_reward_of_sampled_plans(tmp_path):
    planner = _planner()
    res = reinforce(planner, DATA, reward, _cfg(steps=40), tmp_path)
    rewards = [r["reward_mean"] for r in res.history]
    assert np.mean(rewards[-5:]) > np.mean(rewards[:5]) + 0.15, rewards
    assert res.reward_samples_per_s > 0 and (tmp_path / "rl_summary.json").is_file()


@pytest.mark.parametrize("anchor", [{"bc_weight": 5.0}, {"kl_weight": 50.0}])
def test_anchors_hold_the_policy_near_the_stage2_policy(tmp_path, anchor):
    """A reward that pays for drifting away: with an anchor the policy drifts less than without."""
    away = lambda idx, poses: 1 - reward(idx, poses)  # noqa: E731
    ego = torch.from_numpy(np.stack([x.ego_state.as_array() for x, _ in DATA]))
    start = _planner().decoder.predict(None, None, ego, None).detach()

    def drift(**kw):
        res = reinforce(_planner(), DATA, away, _cfg(steps=15, **kw), tmp_path / str(len(kw)))
        return (res.planner.decoder.predict(None, None, ego, None) - start).abs().mean().item(), res.history[-1]

    free, _ = drift()
    held, last = drift(**anchor)
    assert held < 0.7 * free, (held, free)
    assert ("bc_loss" in last) == ("bc_weight" in anchor) and ("kl" in last) == ("kl_weight" in anchor)


def test_a_killed_run_resumes_to_the_same_weights(tmp_path):
    full = reinforce(_planner(), DATA, reward, _cfg(steps=6, checkpoint_every=3), tmp_path / "full")

    class Killed(Exception):
        pass

    def kill(step, record):
        if step == 4:
            raise Killed

    with pytest.raises(Killed):
        reinforce(_planner(), DATA, reward, _cfg(steps=6, checkpoint_every=3), tmp_path / "cut", callbacks=[kill])
    resumed = reinforce(_planner(), DATA, reward, _cfg(steps=6, checkpoint_every=3), tmp_path / "cut", resume=True)
    for k, v in full.planner.decoder.state_dict().items():
        assert torch.equal(v, resumed.planner.decoder.state_dict()[k]), k
    with pytest.raises(Exception, match="different RL run"):
        reinforce(_planner(seed=1), DATA, reward, _cfg(steps=6, checkpoint_every=3), tmp_path / "cut", resume=True)


@pytest.mark.slow
def test_a_sigkilled_run_resumes_to_the_same_weights(tmp_path):
    """A hard kill (SIGKILL after step 4, the last checkpoint at step 3): no cleanup runs, and resuming from what is
    on disk ends with the weights of an uninterrupted run, each step logged once."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    from geovla_core.recipe.checkpoint import list_checkpoints

    run = tmp_path / "killed"
    env = {k: v for k, v in os.environ.items() if k not in ("WORLD_SIZE", "RANK", "LOCAL_RANK")}
    proc = subprocess.run([sys.executable, str(Path(__file__).with_name("_rl_child.py")), str(run), "--steps", "6",
                           "--every", "3", "--kill-at", "4"], env={**env, "OMP_NUM_THREADS": "1"},
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == -9, proc.stderr[-2000:]  # it really died by SIGKILL
    assert not (run / "rl_summary.json").exists() and not (run / "planner").exists()
    assert [p.name for p in list_checkpoints(run / "checkpoints")] == ["step-00000003.safetensors"]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the child runs single-threaded; match it for bitwise-equal float sums
    try:
        ran = []
        resumed = reinforce(_planner(), DATA, reward, _cfg(steps=6, checkpoint_every=3), run, resume=True,
                            callbacks=[lambda step, record: ran.append(step)])
        straight = reinforce(_planner(), DATA, reward, _cfg(steps=6, checkpoint_every=3), tmp_path / "straight")
    finally:
        torch.set_num_threads(threads)
    assert ran == [4, 5, 6]  # it went on from the step-3 checkpoint
    for k, v in straight.planner.decoder.state_dict().items():
        assert torch.equal(v, resumed.planner.decoder.state_dict()[k]), k
    steps = [json.loads(line)["step"] for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(1, 7))  # step 4, logged before the kill, is redone and logged once


def test_the_backbone_stays_frozen(tmp_path):
    """The VLM is frozen in RL (DiffGRPO): its weights end bitwise unchanged, and a decoder that shares or writes
    backbone weights is refused."""
    from geovla_core.recipe.lora import FrozenParameterError

    planner = _planner()
    before = {k: v.clone() for k, v in planner.backbone.state_dict().items()}
    reinforce(planner, DATA, reward, _cfg(steps=3), tmp_path / "ok")
    assert all(torch.equal(v, planner.backbone.state_dict()[k]) for k, v in before.items())

    shared = _planner()
    shared.decoder.shared = shared.backbone.embed
    with pytest.raises(FrozenParameterError, match="shares parameters"):
        reinforce(shared, DATA, reward, _cfg(steps=1), tmp_path / "shared")

    class Sneaky(GaussianPolicy):
        def __init__(self, backbone):
            super().__init__()
            self.__dict__["bb"] = backbone  # not a submodule: hidden from parameters()

        def rl_log_prob(self, *args):
            with torch.no_grad():
                self.bb.conv[0].bias.add_(1e-3)
            return super().rl_log_prob(*args)

    sneaky = _planner()
    sneaky.decoder = Sneaky(sneaky.backbone)
    with pytest.raises(FrozenParameterError, match=r"backbone weights changed during RL: conv\.0\.bias"):
        reinforce(sneaky, DATA, reward, _cfg(steps=1), tmp_path / "sneaky")


def test_a_decoder_without_rl_methods_is_refused(tmp_path):
    planner = _planner()
    planner.decoder.rl_sample = None
    with pytest.raises(ValidationError, match="rl_sample"):
        reinforce(planner, DATA, reward, _cfg(steps=1), tmp_path)
