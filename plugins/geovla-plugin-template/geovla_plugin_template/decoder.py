"""The action decoder: an MLP over pooled backbone features, ego history, ego state and command."""

from __future__ import annotations

import torch
from torch import nn

from geovla_core import BackboneOutput


class MLPDecoder(nn.Module):
    def __init__(self, hidden_size: int = 64, history_len: int = 4, num_poses: int = 8, interval_s: float = 0.5,
                 width: int = 256):
        super().__init__()
        self.num_poses, self.interval_s = num_poses, interval_s
        inputs = hidden_size + history_len * 3 + 4 + 4  # features, history, (vx, vy, ax, ay), command one-hot
        self.net = nn.Sequential(nn.Linear(inputs, width), nn.GELU(), nn.Linear(width, width), nn.GELU(),
                                 nn.Linear(width, num_poses * 3))

    def predict(self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor,
                command: torch.Tensor) -> torch.Tensor:
        x = torch.cat([
            features.mean_pool(),
            history.flatten(1),
            ego_state,
            nn.functional.one_hot(command, 4).to(ego_state.dtype),
        ], 1)
        return self.net(x).view(-1, self.num_poses, 3)

    def loss(self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor,
             command: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return nn.functional.l1_loss(self.predict(features, history, ego_state, command), target)
