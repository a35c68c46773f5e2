"""Target normalisation, the ego-status vector and the prompt of ReCogDrive's planner."""

from __future__ import annotations

import numpy as np
import torch

from geovla_core import Command, EgoState

from .configuration_recogdrive import ReCogDriveConfig


class TrajectoryNormalizer:
    """Min-max normalisation of ``(..., 3)`` poses to ``[-1, 1]`` with fixed ranges.

    As in ReCogDrive's ``norm_odo``, targets are *not* clamped (a plan outside the ranges trains as it is);
    only sampled outputs are clipped to ``[-1, 1]`` before :meth:`denormalize` (its ``final_action_clip_value``).
    """

    def __init__(self, config: ReCogDriveConfig) -> None:
        lo, hi = zip(*config.target_ranges)
        self.low = torch.tensor(lo, dtype=torch.float32)
        self.high = torch.tensor(hi, dtype=torch.float32)

    def normalize(self, poses: torch.Tensor) -> torch.Tensor:
        lo, hi = self.low.to(poses), self.high.to(poses)
        return 2.0 * (poses - lo) / (hi - lo) - 1.0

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


#: ReCogDrive's system message (``recogdrive/models/recogdrive/backbone.py``), verbatim
SYSTEM_MESSAGE = """
You are a vehicle trajectory prediction model for autonomous driving. Your task is to predict the ego vehicle's 4-second trajectory based on the following inputs: multi-view images from 8 cameras, ego vehicle states (position), and discrete navigation commands. The input provides a 2-second history, and your output should ensure a safe trajectory for the next 4 seconds. Your predictions must adhere to the following metrics:
1. **No at-fault Collisions (NC)**: Avoid collisions with other objects/vehicles.
2. **Drivable Area Compliance (DAC)**: Stay within the drivable area.
3. **Time to Collision (TTC)**: Maintain a safe distance from other vehicles.
4. **Ego Progress (EP)**: Ensure the ego vehicle moves forward without being stuck.
5. **Comfort (C)**: Avoid sharp turns and sudden decelerations.
6. **Driving Direction Compliance (DDC)**: Align with the intended driving direction.
For evaluation, use the **PDM Score**, which combines these metrics: **PDM Score** = NC * DAC * (5*TTC + 5*EP + 2*C + 0*DDC) / 12.
Your predictions will be evaluated through a non-reactive 4-second simulation with an LQR controller and background actors following their recorded trajectories. The better your predictions, the higher your score.
"""

OUTPUT_REQUIREMENTS = ("\nOutput requirements:\n- Predict 8 future trajectory points\n"
                       "- Each point format: (x:float, y:float, heading:float)\n"
                       "- Use [PT, ...] to encapsulate the trajectory\n"
                       "- Maintain numerical precision to 2 decimal places")

_COMMANDS = {Command.LEFT: "TURN LEFT", Command.STRAIGHT: "GO STRAIGHT", Command.RIGHT: "TURN RIGHT"}


def format_number(value: float) -> str:
    """ReCogDrive's number format: signed, 2 decimals, and ``0.0`` for anything that rounds to within 0.01."""
    return f"{value:+.2f}" if abs(round(float(value), 2)) > 1e-2 else "0.0"


class ReCogDrivePromptBuilder:
    """The question ReCogDrive asks its VLM: image, the 4 history poses, the command and its output rules.

    ``chat_template=True`` wraps it as ReCogDrive's InternVL2.5 backbone does (its system message in an
    ``<|im_start|>`` conversation, the assistant turn open); the default gives the question alone, for
    backbones that apply their own template.
    """

    def __init__(self, chat_template: bool = False) -> None:
        self.chat_template = chat_template

    def __call__(self, history: np.ndarray, ego_state: EgoState, command: Command) -> str:
        hist = np.asarray(history, dtype=np.float64)
        m = len(hist)
        history_str = " ".join(f"   - t-{m - 1 - i}: ({format_number(x)}, {format_number(y)}, {format_number(h)})"
                               for i, (x, y, h) in enumerate(hist))
        command_str = _COMMANDS.get(Command.parse(command), "UNKNOWN")
        question = ("<image>\nAs an autonomous driving system, predict the vehicle's trajectory based on:\n"
                    "1. Visual perception from front camera view\n"
                    f"2. Historical motion context (last {m} timesteps):{history_str}\n"
                    f"3. Active navigation command: [{command_str}]" + OUTPUT_REQUIREMENTS)
        if not self.chat_template:
            return question
        return (f"<|im_start|>system\n{SYSTEM_MESSAGE}<|im_end|>\n<|im_start|>user\n{question}<|im_end|>\n"
                "<|im_start|>assistant\n")
