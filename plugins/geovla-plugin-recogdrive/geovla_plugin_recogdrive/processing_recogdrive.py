"""Target normalisation and the ego-status vector of ReCogDrive's planner."""

from __future__ import annotations

import torch

from .configuration_recogdrive import ReCogDriveConfig


class TrajectoryNormalizer:
    """Min-max normalisation of ``(..., 3)`` poses to ``[-1, 1]`` with fixed ranges, clamped both ways."""

    def __init__(self, config: ReCogDriveConfig) -> None:
        lo, hi = zip(*config.target_ranges)
        self.low = torch.tensor(lo, dtype=torch.float32)
        self.high = torch.tensor(hi, dtype=torch.float32)

    def normalize(self, poses: torch.Tensor) -> torch.Tensor:
        lo, hi = self.low.to(poses), self.high.to(poses)
        return (2.0 * (poses - lo) / (hi - lo) - 1.0).clamp(-1.0, 1.0)

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        lo, hi = self.low.to(x), self.high.to(x)
        return (x.clamp(-1.0, 1.0) + 1.0) * 0.5 * (hi - lo) + lo


def ego_status(ego_state: torch.Tensor, command: torch.Tensor, state_scale: float) -> torch.Tensor:
    """NAVSIM's 8-d status: command one-hot (4), velocity (2), acceleration (2) (the latter scaled)."""
    one_hot = torch.nn.functional.one_hot(command.long(), 4).to(ego_state.dtype)
    return torch.cat([one_hot, ego_state / state_scale], -1)


def constant_velocity(ego_state: torch.Tensor, num_poses: int, interval_s: float) -> torch.Tensor:
    """``(B, num_poses, 3)`` poses of keeping the current ego-frame velocity ``ego_state[:, :2]``, heading 0."""
    t = interval_s * torch.arange(1, num_poses + 1, device=ego_state.device, dtype=ego_state.dtype)
    xy = ego_state[:, None, :2] * t[None, :, None]
    return torch.cat([xy, torch.zeros_like(xy[..., :1])], -1)
