"""The auxiliary projection heads g_v, g_t and the temperature: trained in stage 1, then discarded."""

from __future__ import annotations

import math

import torch
from torch import nn

from .config import HeadSettings, LossSettings


def projection_head(in_dim: int, settings: HeadSettings) -> nn.Sequential:
    """``[LayerNorm] -> Linear`` or ``[LayerNorm] -> Linear -> GELU -> Linear`` into d_z."""
    layers: list[nn.Module] = [nn.LayerNorm(in_dim)] if settings.input_norm else []
    if settings.hidden > 0:
        layers += [nn.Linear(in_dim, settings.hidden), nn.GELU(), nn.Linear(settings.hidden, settings.dim)]
    else:
        layers.append(nn.Linear(in_dim, settings.dim))
    return nn.Sequential(*layers)


class ContrastiveHeads(nn.Module):
    """g_v (vision), g_t (text) and ``logit_scale = 1 / tau`` (a parameter when learned, else a buffer)."""

    def __init__(self, vision_dim: int, text_dim: int, heads: HeadSettings, loss: LossSettings):
        super().__init__()
        self.g_v = projection_head(vision_dim, heads)
        self.g_t = projection_head(text_dim, heads)
        init = torch.tensor(math.log(1.0 / loss.tau))
        if loss.learn_tau:
            self.log_logit_scale = nn.Parameter(init)
        else:
            self.register_buffer("log_logit_scale", init)
        self.max_log_scale = math.log(loss.max_logit_scale)

    def logit_scale(self) -> torch.Tensor:
        return self.log_logit_scale.clamp(max=self.max_log_scale).exp()
