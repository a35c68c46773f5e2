"""ReCogDrive decoder configuration: DiT sizes, diffusion schedule, target ranges, validation.

Defaults are tiny (CPU tests); the ``original`` preset gives the published small planner
(D 384 = 8 heads x 48, 16 DiT blocks), ``original-large`` the large one (D 1536). ``to_dict``/``from_dict``/
presets: the core's :class:`~geovla_core.DecoderConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from geovla_core import ConfigError, DecoderConfig

#: ReCogDrive's min-max ranges of the NAVSIM targets (x, y in metres, heading in radians)
TARGET_RANGES: tuple[tuple[float, float], ...] = ((-1.57, 65.17), (-19.68, 22.32), (-1.67, 1.86))


@dataclass
class ReCogDriveConfig(DecoderConfig):
    name = "recogdrive"
    # ReCogDrive's planner (make_recogdrive_config): small D 384 = 8 heads x 48, large D 1536 = 32 heads x 48;
    # 16 DiT blocks, 100/5 DDIM steps, its stochastic sampler, no constant-velocity tokens
    presets = {
        "original": dict(d_model=384, num_heads=8, num_layers=16, cv_anchor=False, sampler="stochastic"),
        "original-large": dict(d_model=1536, num_heads=32, num_layers=16, cv_anchor=False, sampler="stochastic"),
    }

    num_poses: int = 8
    interval_s: float = 0.5
    history_len: int = 4
    d_model: int = 64
    num_layers: int = 4  # DiT blocks, alternating self-attention (even) and cross-attention (odd)
    num_heads: int = 4
    ffn_dim: int = 0  # SwiGLU hidden size; 0 = d_model (ReCogDrive's SwiGLUFFN default)
    train_timesteps: int = 100
    inference_steps: int = 5
    noise_repeats: int = 1  # (timestep, noise) draws per sample and training step, sharing its context
    sample_seed: int = 0  # initial DDIM noise is drawn from this seed, so inference is deterministic
    # scale of the initial noise x_T: 1.0 is the standard DDIM draw; 0.0 starts at the prior mean (x_T = 0)
    # (docs/experiments/2026-12-15-quickstart-settings.md)
    initial_noise_scale: float = 1.0
    target_ranges: tuple[tuple[float, float], ...] = TARGET_RANGES
    history_scale: float = 10.0
    state_scale: float = 10.0
    rope_base: float = 10000.0
    # the constant-velocity pose concatenated to every noisy action token (geovla's addition: in neither
    # ReCogDrive nor DiffusionDrive; off in the original preset)
    cv_anchor: bool = True
    # inference sampler: "deterministic" (eta 0 from the seeded x_T above) or "stochastic" (ReCogDrive's
    # evaluation sampler: a fresh x_T each call, eta 1, noise clipped to +-eval_noise_clip, std >= eval_std_floor)
    sampler: str = "deterministic"
    eval_noise_clip: float = 1.0
    eval_std_floor: float = 1e-4

    def __post_init__(self) -> None:
        self.target_ranges = tuple((float(lo), float(hi)) for lo, hi in self.target_ranges)  # type: ignore[assignment]
        self.validate()

    def validate(self) -> None:
        for name in ("num_poses", "history_len", "d_model", "num_layers", "num_heads", "train_timesteps",
                     "inference_steps", "noise_repeats"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
                raise ConfigError(f"recogdrive config field '{name}' must be a positive integer, got {value!r}")
        if not isinstance(self.ffn_dim, int) or self.ffn_dim < 0:
            raise ConfigError(f"recogdrive config field 'ffn_dim' must be a non-negative integer, got {self.ffn_dim!r}")
        if self.d_model % self.num_heads or (self.d_model // self.num_heads) % 2:
            raise ConfigError(f"recogdrive config: d_model {self.d_model} / num_heads {self.num_heads} must be an "
                              f"even integer head size (RoPE rotates pairs)")
        if self.inference_steps > self.train_timesteps:
            raise ConfigError(f"recogdrive config: inference_steps {self.inference_steps} exceeds "
                              f"train_timesteps {self.train_timesteps}")
        if len(self.target_ranges) != 3 or any(not hi > lo for lo, hi in self.target_ranges):
            raise ConfigError(f"recogdrive config field 'target_ranges' must be 3 (low, high) pairs with "
                              f"high > low, got {self.target_ranges!r}")
        if not 0.0 <= float(self.initial_noise_scale) <= 1.0:
            raise ConfigError(f"recogdrive config field 'initial_noise_scale' must be in [0, 1], "
                              f"got {self.initial_noise_scale!r}")
        if self.sampler not in ("deterministic", "stochastic"):
            raise ConfigError(f"recogdrive config field 'sampler' must be 'deterministic' or 'stochastic', "
                              f"got {self.sampler!r}")
        if not isinstance(self.cv_anchor, bool):
            raise ConfigError(f"recogdrive config field 'cv_anchor' must be true or false, got {self.cv_anchor!r}")
        for name in ("interval_s", "history_scale", "state_scale", "rope_base", "eval_noise_clip", "eval_std_floor"):
            if not float(getattr(self, name)) > 0:
                raise ConfigError(f"recogdrive config field '{name}' must be positive, got {getattr(self, name)!r}")

    @property
    def swiglu_dim(self) -> int:
        return self.ffn_dim or self.d_model

    @classmethod
    def original(cls, size: str = "small", **overrides: Any) -> ReCogDriveConfig:
        """ReCogDrive's planner (``make_recogdrive_config``): ``small`` D 384 = 8 heads x 48, ``large`` D 1536 =
        32 heads x 48; 16 DiT blocks, 100/5 DDIM steps, its stochastic sampler, no constant-velocity tokens."""
        if size not in ("small", "large"):
            raise ConfigError(f"recogdrive original preset size must be 'small' or 'large', got {size!r}")
        return cls.from_preset("original" if size == "small" else "original-large", overrides)


#: ReCogDrive's optimiser for planner training (AdamW 1e-4, wd 1e-4, betas 0.9/0.95, warmup then cosine to
#: 1e-6, gradient clip 1.0), as a stage-2 ``optim`` section: ``{"optim": ORIGINAL_OPTIM}``
ORIGINAL_OPTIM: dict[str, Any] = {"lr": 1e-4, "weight_decay": 1e-4, "betas": [0.9, 0.95], "warmup_steps": 100,
                                  "min_lr_ratio": 1e-2, "grad_clip": 1.0}
