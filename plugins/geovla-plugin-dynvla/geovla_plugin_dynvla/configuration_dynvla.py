"""DynVLA decoder configuration: sizes, the FAST action tokenizer's parameters, validation.

Defaults are tiny (CPU tests); the ``original`` preset gives the published sizes (an Emu3-8B-sized
autoregressive decoder and a 2048-token FAST vocabulary). ``to_dict``/``from_dict``/presets: the core's
:class:`~geovla_core.DecoderConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from geovla_core import ConfigError, DecoderConfig


@dataclass
class DynVLAConfig(DecoderConfig):
    """Everything needed to rebuild the decoder and its tokenizer (saved as JSON next to the weights)."""

    name = "dynvla"
    # DynVLA's token interface at its published scale (see original())
    presets = {"original": dict(d_model=4096, num_layers=32, num_heads=32, ffn_dim=14336, ffn_type="swiglu",
                                vocab_size=2048, normalization="quantile", bpe=True, cv_prefix=False,
                                dynamics_transitions=2, past_frame=True)}

    num_poses: int = 8
    interval_s: float = 0.5
    history_len: int = 4
    # autoregressive transformer decoder (cross-attends to the backbone's hidden states)
    d_model: int = 128
    num_layers: int = 2
    num_heads: int = 4
    ffn_dim: int = 512
    ffn_type: str = "gelu"  # "gelu" (ffn_dim is the GELU width) or "swiglu" (ffn_dim is the SwiGLU width, Llama-style)
    dropout: float = 0.0
    # FAST action tokenizer: per-step deltas -> normalisation -> DCT -> round(coef * dct_scale) -> BPE
    vocab_size: int = 1024
    dct_scale: float = 10.0
    normalization: str = "quantile"  # "quantile" (FAST: 1st/99th percentile -> -1/1) or "units" (/ action_units)
    action_quantiles: Optional[list[list[float]]] = None  # fitted [q01, q99] per dimension (None: not fitted yet)
    fit_on_train: bool = True  # stage 2 fits the quantiles and BPE merges on its training targets
    bpe: bool = True  # byte-pair merges; False: one token per quantised value
    action_units: tuple[float, float, float] = (1.0, 1.0, 0.1)
    max_coefficient: int = 320
    tokenizer_corpus_size: int = 4000
    seed: int = 0
    # geovla's addition, not in DynVLA (off in the original preset): the constant-velocity plan's two DC
    # symbols in the prefix
    cv_prefix: bool = True
    # DynVLA's dynamics tokens: <BOD> (4 ego + 4 env codes) x transitions <EOD> before <BOA> (0 = none); the
    # tokenizer (modeling_dynamics: separate ego/env VQ codebooks over camera frames 1 s apart) is fitted by stage 2
    dynamics_transitions: int = 0
    dynamics_codes: int = 64
    dynamics_queries: int = 4
    dynamics_fit_steps: int = 300
    dynamics_fitted: bool = False
    # DynVLA decodes with the VLM itself: the backbone's LLM continues the prompt with these tokens as new rows
    # of its vocabulary (needs a backbone offering geovla_core.LanguageModelBackbone); off: the separate decoder
    decode_with_backbone: bool = False
    # with decode_with_backbone: a decoder-LoRA of this rank on the LLM's linear layers (0: none), part of psi and
    # distinct from stage 1's LoRA (merged into the frozen backbone); scale alpha / rank
    decoder_lora_rank: int = 0
    decoder_lora_alpha: float = 16.0
    # filled when the backbone is attached: [module name, in_features, out_features] of each adapted layer
    decoder_lora_modules: Optional[list[list[Any]]] = None
    action_loss_weight: float = 1.0  # SFT loss = CE(dynamics) + action_loss_weight * CE(actions)
    # DynVLA's second input image: the front camera 1 s before t, encoded by the same backbone; the decoder
    # cross-attends to both frames' tokens (a learned embedding says which frame a token is of). On in original()
    past_frame: bool = False
    # inputs scaling for the conditioning MLPs (metres, m/s)
    history_scale: float = 10.0
    state_scale: float = 10.0
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.action_units = tuple(float(u) for u in self.action_units)  # type: ignore[assignment]
        self.validate()

    def validate(self) -> None:
        positive = ("num_poses", "history_len", "d_model", "num_layers", "num_heads", "ffn_dim", "vocab_size",
                    "max_coefficient", "tokenizer_corpus_size")
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
                raise ConfigError(f"dynvla config field '{name}' must be a positive integer, got {value!r}")
        for name in ("interval_s", "dct_scale", "history_scale", "state_scale"):
            if not float(getattr(self, name)) > 0:
                raise ConfigError(f"dynvla config field '{name}' must be positive, got {getattr(self, name)!r}")
        if self.d_model % self.num_heads:
            raise ConfigError(f"dynvla config: d_model {self.d_model} is not divisible by num_heads {self.num_heads}")
        if len(self.action_units) != 3 or min(self.action_units) <= 0:
            raise ConfigError(f"dynvla config field 'action_units' must be 3 positive numbers, got {self.action_units!r}")
        if not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f"dynvla config field 'dropout' must be in [0, 1), got {self.dropout!r}")
        if self.ffn_type not in ("gelu", "swiglu"):
            raise ConfigError(f"dynvla config field 'ffn_type' must be 'gelu' or 'swiglu', got {self.ffn_type!r}")
        if self.normalization not in ("quantile", "units"):
            raise ConfigError(f"dynvla config field 'normalization' must be 'quantile' or 'units', "
                              f"got {self.normalization!r}")
        q = self.action_quantiles
        if q is not None and (len(q) != 3 or any(len(r) != 2 or not float(r[1]) >= float(r[0]) for r in q)):
            raise ConfigError(f"dynvla config field 'action_quantiles' must be 3 [low, high] pairs, got {q!r}")
        for name in ("dynamics_transitions",):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 0:
                raise ConfigError(f"dynvla config field '{name}' must be a non-negative integer, got {getattr(self, name)!r}")
        for name in ("dynamics_codes", "dynamics_queries", "dynamics_fit_steps"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) <= 0:
                raise ConfigError(f"dynvla config field '{name}' must be a positive integer, got {getattr(self, name)!r}")
        if not isinstance(self.decoder_lora_rank, int) or isinstance(self.decoder_lora_rank, bool) \
                or self.decoder_lora_rank < 0:
            raise ConfigError(f"dynvla config field 'decoder_lora_rank' must be a non-negative integer, "
                              f"got {self.decoder_lora_rank!r}")
        if self.decoder_lora_rank and not self.decode_with_backbone:
            raise ConfigError("dynvla config field 'decoder_lora_rank' needs decode_with_backbone: true (the LoRA "
                              "adapts the backbone's LLM while it decodes)")
        if not float(self.decoder_lora_alpha) > 0:
            raise ConfigError(f"dynvla config field 'decoder_lora_alpha' must be positive, got {self.decoder_lora_alpha!r}")
        mods = self.decoder_lora_modules
        if mods is not None and (not isinstance(mods, list) or any(
                not isinstance(m, (list, tuple)) or len(m) != 3 or not isinstance(m[0], str) for m in mods)):
            raise ConfigError("dynvla config field 'decoder_lora_modules' must be a list of [name, in, out]")
        if not float(self.action_loss_weight) > 0:
            raise ConfigError(f"dynvla config field 'action_loss_weight' must be positive, got {self.action_loss_weight!r}")
        for name in ("fit_on_train", "bpe", "cv_prefix", "dynamics_fitted", "decode_with_backbone", "past_frame"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"dynvla config field '{name}' must be true or false, got {getattr(self, name)!r}")
        if self.vocab_size < 2 * self.max_coefficient + 1:
            raise ConfigError(
                f"dynvla config: vocab_size {self.vocab_size} is smaller than the base alphabet of "
                f"2 * max_coefficient + 1 = {2 * self.max_coefficient + 1} quantised values"
            )

    @property
    def num_coefficients(self) -> int:
        """Symbols per trajectory before BPE: one per pose and dimension."""
        return self.num_poses * 3

    @classmethod
    def original(cls, **overrides: Any) -> DynVLAConfig:
        """DynVLA's token interface at its published scale: an Emu3-8B-sized Llama-style decoder (d 4096,
        32 layers, 32 heads, SwiGLU width 14336), FAST with quantile normalisation, scale 10 and 2048 BPE
        tokens, no constant-velocity symbols, 2 x (4 ego + 4 environment) dynamics tokens before the actions,
        and both input images (the front camera at t - 1 s and at t, ``past_frame``).

        In DynVLA the VLM itself decodes these tokens: ``decode_with_backbone=True`` does that (the
        backbone's LLM continues the prompt, the tokens are new rows of its vocabulary, stage 2 trains only
        those rows and the conditioning MLPs). The preset keeps the separate decoder by default; the
        plugin README says how the two differ.
        """
        return cls.from_preset("original", overrides)
