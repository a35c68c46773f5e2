"""DDIM with the cosine ("squaredcos_cap_v2") beta schedule, epsilon prediction (as in ReCogDrive).

Training: ``x_t = sqrt(abar_t) x_0 + sqrt(1 - abar_t) eps`` with ``t`` uniform in ``[0, T)``.
Inference: ``inference_steps`` deterministic DDIM steps (eta = 0) at leading-spaced timesteps
(``T=100, 5 steps -> 80, 60, 40, 20, 0``), the predicted ``x_0`` clipped to ``[-1, 1]``.
"""

from __future__ import annotations

import math

import torch


def cosine_betas(timesteps: int, max_beta: float = 0.999) -> torch.Tensor:
    """Nichol & Dhariwal's cosine schedule: ``abar(t) = cos^2(((t / T) + 0.008) / 1.008 * pi / 2)``."""
    def abar(t: float) -> float:
        return math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2

    return torch.tensor([min(1 - abar((i + 1) / timesteps) / abar(i / timesteps), max_beta) for i in range(timesteps)],
                        dtype=torch.float64)


class DDIMScheduler:
    def __init__(self, train_timesteps: int = 100, inference_steps: int = 5) -> None:
        self.train_timesteps = train_timesteps
        self.alphas_cumprod = torch.cumprod(1.0 - cosine_betas(train_timesteps), 0)
        ratio = train_timesteps // inference_steps
        self.timesteps = (torch.arange(inference_steps) * ratio).flip(0).long()
        self.ratio = ratio

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        abar = self.alphas_cumprod.to(x0.device)[t].to(x0.dtype).view(-1, *([1] * (x0.dim() - 1)))
        return abar.sqrt() * x0 + (1 - abar).sqrt() * noise

    def step(self, eps: torch.Tensor, t: int, x_t: torch.Tensor) -> torch.Tensor:
        """One deterministic DDIM update from timestep ``t`` to ``t - ratio`` (abar = 1 past the end)."""
        abar_t = float(self.alphas_cumprod[t])
        prev = t - self.ratio
        abar_prev = float(self.alphas_cumprod[prev]) if prev >= 0 else 1.0
        x0 = ((x_t - math.sqrt(1 - abar_t) * eps) / math.sqrt(abar_t)).clamp(-1.0, 1.0)
        return math.sqrt(abar_prev) * x0 + math.sqrt(1 - abar_prev) * eps
