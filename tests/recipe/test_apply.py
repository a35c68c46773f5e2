"""geovla_core.apply on a planner written only here: not one of geovla's, inheriting nothing from it."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

import geovla_core
from geovla_core import ValidationError
from geovla_core.recipe.apply import run_apply
from geovla_core.recipe.synthetic import make_synthetic_geoqa
from geovla_core.testing import planning_dataset, torch_threads


class HomeBackbone(nn.Module):
    """Someone's backbone: patch tokens + character-bigram text tokens, both through Linear layers."""

    def __init__(self, d: int = 24):
        super().__init__()
        self.hidden_size = self.vision_feature_dim = self.text_feature_dim = d
        self.patch = nn.Conv2d(3, d, 8, 8)
        self.vis_mlp = nn.Linear(d, d)
        self.chars = nn.Embedding(128, d)
        self.txt_mlp = nn.Linear(d, d)
        self.lm = nn.Linear(d, 128)

    def _img(self, images):
        return self.vis_mlp(self.patch(images).flatten(2).transpose(1, 2))

    def _txt(self, texts):
        ids = [[min(ord(c), 127) for c in t[:48]] or [32] for t in texts]
        width = max(map(len, ids))
        t = torch.zeros(len(ids), width, dtype=torch.long)
        m = torch.zeros(len(ids), width, dtype=torch.long)
        for i, r in enumerate(ids):
            t[i, : len(r)], m[i, : len(r)] = torch.tensor(r), 1
        return self.txt_mlp(self.chars(t)), m, t

    def encode(self, images, prompts):
        v = self._img(images)
        t, m, _ = self._txt(prompts)
        return geovla_core.BackboneOutput(torch.cat([v, t], 1), torch.cat([torch.ones(v.shape[:2], dtype=torch.long), m], 1))

    def pool_vision(self, images):
        return self._img(images).mean(1)

    def pool_text(self, texts):
        t, m, _ = self._txt(texts)
        return (t * m[..., None]).sum(1) / m.sum(1, keepdim=True)

    def qa_loss(self, images, questions, answers):
        ctx = self.pool_vision(images) + self.pool_text(questions)
        t, m, ids = self._txt(answers)
        logits = self.lm(ctx[:, None] + t)[:, :-1]
        nll = nn.functional.cross_entropy(logits.transpose(1, 2), ids[:, 1:], reduction="none")
        return (nll * m[:, 1:]).sum() / m[:, 1:].sum()

    def lora_targets(self):
        return geovla_core.LoraTargets(vision=["vis_mlp"], llm=["txt_mlp"])


class HomeDecoder(nn.Module):
    num_poses, interval_s = 8, 0.5

    def __init__(self, d: int = 24):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(d + 4 + 4, 64), nn.Tanh(), nn.Linear(64, 16))

    def predict(self, features, history, ego_state, command):
        x = torch.cat([features.mean_pool(), ego_state / 10, nn.functional.one_hot(command, 4).float()], 1)
        xy = self.net(x).view(-1, 8, 2) * 10
        return torch.cat([xy, torch.zeros_like(xy[..., :1])], -1)

    def loss(self, features, history, ego_state, command, target):
        return (self.predict(features, history, ego_state, command) - target)[..., :2].abs().mean()


class HomePlanner:
    """Plain class: a backbone, a prompt function, a decoder and plan(); no geovla base class."""

    def __init__(self):
        self.backbone = HomeBackbone()
        self.decoder = HomeDecoder()
        self.prompt_builder = lambda history, ego, command: f"drive {command.name.lower()} at {ego.speed:.0f}"

    def plan(self, inputs):
        feats = self.backbone.encode(geovla_core.images_to_tensor(inputs.image),
                                     [self.prompt_builder(inputs.history, inputs.ego_state, inputs.command)])
        out = self.decoder.predict(feats, torch.from_numpy(inputs.history[None]).float(),
                                   torch.from_numpy(inputs.ego_state.as_array()[None]),
                                   torch.tensor([int(inputs.command)]))
        return geovla_core.Trajectory(out[0].detach().numpy().astype(np.float64))


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


CONFIG = {
    "pretrain": {"max_steps": 4, "device": "cpu", "progress": False, "tensorboard": False, "checkpoint_every": 0,
                 "lora": {"rank": 4, "alpha": 8, "dropout": 0.0}, "heads": {"dim": 16},
                 "data": {"batch_size": 4, "eval_size": 4}, "optim": {"warmup_steps": 0, "lr": 1e-2}},
    "finetune": {"epochs": 15, "batch_size": 8, "progress": False, "device": "cpu", "optim": {"lr": 3e-3}},
}


def test_a_foreign_planner_gains_geometry_pretraining_through_apply(tmp_path):
    torch.manual_seed(0)
    planner = HomePlanner()
    data = planning_dataset(16)
    before_backbone = {k: v.clone() for k, v in planner.backbone.state_dict().items()}
    before_plan = planner.plan(data[0][0]).poses
    result = run_apply(planner, CONFIG, qa_dataset=make_synthetic_geoqa(16, 0, 32, 32),
                       plan_dataset=data, output_dir=tmp_path)
    geo = result.planner
    assert geo is planner and type(geo) is HomePlanner  # same object, same class, same plan()
    # stage 1 adapted the LoRA targets (merged into the weights) and nothing else of the backbone
    after = geo.backbone.state_dict()
    assert set(after) == set(before_backbone)  # heads discarded, no LoRA leftovers
    changed = {k for k, v in after.items() if not torch.equal(v, before_backbone[k])}
    assert changed and changed <= {"vis_mlp.weight", "txt_mlp.weight", "vis_mlp.bias", "txt_mlp.bias"}, changed
    assert result.stage1.steps == 4 and result.stage1.history
    # stage 2 trained the decoder with its own loss
    losses = [r["loss"] for r in result.stage2.history]
    assert np.mean(losses[-3:]) < 0.6 * np.mean(losses[:3])
    traj = geo.plan(data[0][0])
    assert isinstance(traj, geovla_core.Trajectory) and traj.poses.shape == (8, 3)
    assert not np.array_equal(traj.poses, before_plan)


def test_apply_is_the_lazy_public_entry_point_and_checks_first(tmp_path):
    from geovla_core.recipe.apply import apply

    assert geovla_core.apply is apply

    class NoDecoder:
        backbone = HomeBackbone()
        prompt_builder = staticmethod(lambda *a: "")

        def plan(self, inputs):
            return None

    with pytest.raises(ValidationError, match="decoder"):
        geovla_core.apply(NoDecoder(), CONFIG, qa_dataset=make_synthetic_geoqa(4), plan_dataset=planning_dataset(2),
                          output_dir=tmp_path)
    assert not any(tmp_path.iterdir())  # refused before any training


def test_unknown_config_sections_are_refused(tmp_path):
    with pytest.raises(geovla_core.ConfigError, match="pretrian"):
        geovla_core.apply(HomePlanner(), {"pretrian": {}}, qa_dataset=make_synthetic_geoqa(4),
                          plan_dataset=planning_dataset(2), output_dir=tmp_path)
