"""DDIM with the cosine ("squaredcos_cap_v2") beta schedule, epsilon prediction (as in ReCogDrive).

Training: ``x_t = sqrt(abar_t) x_0 + sqrt(1 - abar_t) eps`` with ``t`` uniform in ``[0, T)``.
Inference: ``inference_steps`` DDIM steps at leading-spaced timesteps (``T=100, 5 steps -> 80, 60, 40, 20, 0``).

One step is ReCogDrive's ``p_mean_variance``: the predicted ``x_0`` is clipped to ``[-1, 1]``, epsilon is
*re-derived from the clipped x_0* (``eps' = (x_t - sqrt(abar_t) x_0) / sqrt(1 - abar_t)``), and the mean is
``sqrt(abar_prev) x_0 + sqrt(1 - abar_prev - sigma^2) eps'`` with
``sigma = eta sqrt((1 - abar_prev) / (1 - abar_t) (1 - abar_t / abar_prev))``. ``eta = 0`` is deterministic
DDIM; ReCogDrive's stochastic evaluation and its RL chains use ``eta = 1`` (see :meth:`DDIMScheduler.sample`).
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

    def _abars(self, t: int) -> tuple[float, float]:
        prev = t - self.ratio
        return float(self.alphas_cumprod[t]), float(self.alphas_cumprod[prev]) if prev >= 0 else 1.0

    def mean_std(self, eps: torch.Tensor, t: int, x_t: torch.Tensor, eta: float = 0.0,
                 clip: float = 1.0) -> tuple[torch.Tensor, float, torch.Tensor]:
        """``(mean, std, x0)`` of ``p(x_{t - ratio} | x_t)`` (ReCogDrive's ``p_mean_variance`` for DDIM)."""
        abar_t, abar_prev = self._abars(t)
        x0 = ((x_t - math.sqrt(1 - abar_t) * eps) / math.sqrt(abar_t)).clamp(-clip, clip)
        eps = (x_t - math.sqrt(abar_t) * x0) / math.sqrt(1 - abar_t)  # re-derived from the clipped x0
        sigma = max(eta * math.sqrt(max((1 - abar_prev) / (1 - abar_t) * (1 - abar_t / abar_prev), 0.0)), 1e-10)
        mean = math.sqrt(abar_prev) * x0 + math.sqrt(max(1 - abar_prev - sigma ** 2, 0.0)) * eps
        return mean, sigma, x0

    def step(self, eps: torch.Tensor, t: int, x_t: torch.Tensor) -> torch.Tensor:
        """One deterministic DDIM update (eta = 0) from timestep ``t`` to ``t - ratio`` (abar = 1 past the end)."""
        return self.mean_std(eps, t, x_t)[0]

    def sample(self, eps: torch.Tensor, t: int, x_t: torch.Tensor, eta: float, std_floor: float,
               noise_clip: float | None, generator: torch.Generator | None = None) -> torch.Tensor:
        """One stochastic step: ``mean + max(std, std_floor) * clip(z, +-noise_clip)`` with a fresh ``z``."""
        mean, std, _ = self.mean_std(eps, t, x_t, eta)
        z = torch.randn(x_t.shape, generator=generator, dtype=x_t.dtype).to(x_t.device)
        if noise_clip is not None:
            z = z.clamp(-noise_clip, noise_clip)
        return mean + max(std, std_floor) * z
