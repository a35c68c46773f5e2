"""The action decoder: an MLP over pooled backbone features, ego history, ego state and command."""

import torch
from torch import nn

from geovla_core import BackboneOutput

from .configuration_template import TemplateConfig


class MLPDecoder(nn.Module):
    def __init__(self, config: TemplateConfig, feature_dim: int):
        super().__init__()
        self.config, self.num_poses, self.interval_s = config, config.num_poses, config.interval_s
        inputs = feature_dim + config.history_len * 3 + 4 + 4  # features, history, (vx, vy, ax, ay), command one-hot
        self.net = nn.Sequential(nn.Linear(inputs, config.width), nn.GELU(), nn.Linear(config.width, config.width),
                                 nn.GELU(), nn.Linear(config.width, config.num_poses * 3))

    def predict(self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor,
                command: torch.Tensor) -> torch.Tensor:
        command = nn.functional.one_hot(command, 4).to(ego_state.dtype)
        x = torch.cat([features.mean_pool(), history.flatten(1), ego_state, command], 1)
        return self.net(x).view(-1, self.num_poses, 3)

    def loss(self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor,
             command: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return nn.functional.l1_loss(self.predict(features, history, ego_state, command), target)
