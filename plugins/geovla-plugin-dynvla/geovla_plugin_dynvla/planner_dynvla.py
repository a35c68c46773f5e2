"""The DynVLA planner: a backbone, the NAVSIM prompt and the FAST token decoder (save/load: the core's base)."""

from __future__ import annotations

from pathlib import Path

from geovla_core import CURRENT_FRAME, ConfigError, PretrainedPlanner

from .configuration_dynvla import DynVLAConfig
from .modeling_dynvla import DynVLADecoder
from .processing_dynvla import FASTActionTokenizer

TOKENIZER_FILE = "action_tokenizer.json"


class DynVLAPlanner(PretrainedPlanner):
    """``VLAPlanner`` with a :class:`DynVLADecoder`; ``plan(PlanningInput) -> Trajectory`` unchanged."""

    name = "dynvla"
    config_class = DynVLAConfig
    decoder_class = DynVLADecoder
    default_backbone = {"backbone": "llava", "backbone_config": {"tiny": {"seed": 0}}}  # geovla-adapter-hf
    decoder: DynVLADecoder

    #: DynVLA's two input images (``past_frame``): the front camera 1 s before t and at t
    PAST_FRAMES = (-1.0, 0.0)

    @property
    def input_frames(self) -> tuple[float, ...]:
        """The front images the planner reads: ``(-1.0, 0.0)`` with ``past_frame``, else the current one."""
        return self.PAST_FRAMES if self.decoder.config.past_frame else CURRENT_FRAME

    def __init__(self, backbone, decoder: DynVLADecoder, prompt_builder=None) -> None:
        super().__init__(backbone, decoder, prompt_builder)
        if decoder.config.decode_with_backbone:  # the VLM decodes: the decoder runs this backbone's LLM
            decoder.attach_backbone(backbone)

    def __setattr__(self, name: str, value) -> None:
        super().__setattr__(name, value)
        if name == "backbone" and getattr(getattr(self, "decoder", None), "vlm", False):
            self.decoder.attach_backbone(value)  # Phi* replaced the backbone (apply): decode with Phi*

    def extra_files(self) -> dict[str, bytes]:
        return {TOKENIZER_FILE: self.decoder.tokenizer.tokenizer.to_str().encode()}

    @classmethod
    def build_decoder(cls, config: DynVLAConfig, feature_dim: int, directory: Path | None = None) -> DynVLADecoder:
        if directory is None:
            return DynVLADecoder(config, feature_dim)  # trains the FAST tokenizer on synthetic trajectories
        tok_file = directory / TOKENIZER_FILE
        if not tok_file.is_file():
            raise ConfigError(f"{tok_file}: the action tokenizer of the saved planner is missing")
        try:
            tokenizer = FASTActionTokenizer.load(tok_file, config)
        except Exception as exc:  # tokenizers raises plain Exceptions on malformed JSON
            raise ConfigError(f"{tok_file}: cannot read the action tokenizer ({exc})") from None
        return DynVLADecoder(config, feature_dim, tokenizer)


build_planner = DynVLAPlanner.from_config  # the registered factory (see plugin.py)
