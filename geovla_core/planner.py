"""The planner contract: the paper's decomposition of a VLA planner (section 3.1).

    P_t = P(H_t, s_t, c_t)              PromptBuilder
    F_t = Phi(I_t, P_t)                 Backbone        (B, K, d_h)
    Y_t = Pi(F_t, H_t, s_t, c_t)        ActionDecoder   (B, n, 3)

These are :class:`typing.Protocol` classes, so a planner written elsewhere satisfies them by shape
alone ("duck typing"): nothing here has to be inherited. ``Backbone`` and ``ActionDecoder`` are
expected to be ``torch.nn.Module`` objects as well, because the recipe trains their parameters.
``isinstance(obj, Backbone)`` works (runtime-checkable) and checks method names only;
:func:`check_planner` gives the precise list of what is missing.

Tensor conventions: images ``(B, 3, H, W)`` float32 in [0, 1] (see :func:`images_to_tensor`);
history ``(B, m, 3)``; ego state ``(B, 4)`` = (vx, vy, ax, ay); command ``(B,)`` int64 in NAVSIM's
order (0 left, 1 straight, 2 right, 3 unknown); trajectories ``(B, n, 3)`` in the ego frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, Sequence, runtime_checkable

import numpy as np
import torch

from .errors import ValidationError
from .types import (CURRENT_FRAME, Command, EgoState, InvalidPlan, PlanningInput, Trajectory, check_input_frames,
                    plans_from_poses, stack_inputs)


@dataclass
class BackboneOutput:
    """Hidden states F handed to the action decoder, with the mask of valid tokens."""

    hidden_states: torch.Tensor  # (B, K, d_h)
    attention_mask: torch.Tensor  # (B, K), 1 where the token is real
    # per-sample inputs of a decoder-side option (geovla_core.variants), else None; backbones leave it unset
    side: dict[str, torch.Tensor] | None = None
    # the prompt's LLM input sequence (B, K, d_h), from backbones offering LM decoding
    # (geovla_core.backbones.LanguageModelBackbone), else None; a decoder that decodes with the VLM reads it
    lm_inputs: torch.Tensor | None = None
    # (B, K) int64: the input frame (index into the planner's input_frames) each token comes from, when a
    # planner reads more than the current image (encode_frames); None: every token is of the one image
    frame_ids: torch.Tensor | None = None

    def mean_pool(self) -> torch.Tensor:
        """Mean over valid tokens: ``(B, d_h)``."""
        m = self.attention_mask.to(self.hidden_states.dtype).unsqueeze(-1)
        return (self.hidden_states * m).sum(1) / m.sum(1).clamp_min(1.0)


@dataclass
class LoraTargets:
    """Module names (or name suffixes, as peft's ``target_modules`` accepts) that LoRA may adapt."""

    vision: list[str] = field(default_factory=list)
    llm: list[str] = field(default_factory=list)

    @property
    def all(self) -> list[str]:
        return [*self.vision, *self.llm]


@runtime_checkable
class Backbone(Protocol):
    """Phi: the vision-language backbone, plus what stage 1 (geometry-aware pretraining) needs."""

    hidden_size: int  # d_h of F
    vision_feature_dim: int  # size of pool_vision's output
    text_feature_dim: int  # size of pool_text's output

    def encode(self, images: torch.Tensor, prompts: Sequence[str]) -> BackboneOutput:
        """F = Phi(I, P): hidden states of the image and the driving prompt (last layer by default)."""
        ...

    def pool_vision(self, images: torch.Tensor) -> torch.Tensor:
        """Pool(E_v(I)): mean of the vision encoder's tokens, ``(B, vision_feature_dim)``."""
        ...

    def pool_text(self, texts: Sequence[str]) -> torch.Tensor:
        """Pool(E_l(T)): mean of the text path's hidden states over valid tokens, ``(B, text_feature_dim)``."""
        ...

    def qa_loss(self, images: torch.Tensor, questions: Sequence[str], answers: Sequence[str]) -> torch.Tensor:
        """Autoregressive loss on answer tokens only, normalised by the batch's total answer tokens."""
        ...

    def lora_targets(self) -> LoraTargets:
        """Names of the vision-encoder and LLM submodules LoRA may target."""
        ...


@runtime_checkable
class MultiFrameBackbone(Protocol):
    """Optional capability of a :class:`Backbone`: one sequence over several front images and the prompt.

    :func:`encode_frames` uses it when a planner reads earlier frames (``input_frames``); without it each
    frame is encoded with the prompt by :meth:`Backbone.encode` and the token sequences are concatenated.
    """

    def encode_frames(self, images: torch.Tensor, prompts: Sequence[str]) -> BackboneOutput:
        """F over ``images`` ``(B, T, 3, H, W)`` (oldest first, the current one last) and the prompts, with
        ``frame_ids`` set (the frame of each token)."""
        ...


@runtime_checkable
class PromptBuilder(Protocol):
    """P(H, s, c): turns the ego context into the driving prompt text."""

    def __call__(self, history: np.ndarray, ego_state: EgoState, command: Command) -> str: ...


@runtime_checkable
class ActionDecoder(Protocol):
    """Pi: hidden states and ego context to a trajectory, trained with the planner's own loss."""

    num_poses: int
    interval_s: float

    def predict(
        self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor, command: torch.Tensor
    ) -> torch.Tensor:
        """``(B, num_poses, 3)`` future poses in the ego frame (always finite)."""
        ...

    def loss(
        self,
        features: BackboneOutput,
        history: torch.Tensor,
        ego_state: torch.Tensor,
        command: torch.Tensor,
        target: torch.Tensor,
    ) -> torch.Tensor:
        """The planner's original imitation loss against the expert ``target`` ``(B, num_poses, 3)``."""
        ...


@runtime_checkable
class Planner(Protocol):
    """Backbone + prompt builder + decoder, with the planner's unchanged inference interface."""

    backbone: Backbone
    prompt_builder: PromptBuilder
    decoder: ActionDecoder

    def plan(self, inputs: PlanningInput) -> Trajectory: ...


_REQUIRED = {
    "backbone": ("encode", "pool_vision", "pool_text", "qa_loss", "lora_targets", "parameters"),
    "decoder": ("predict", "loss", "parameters"),
}


def check_planner(planner: object) -> None:
    """Raise :class:`ValidationError` listing everything ``planner`` lacks to satisfy the contract."""
    problems: list[str] = []
    for attr in ("backbone", "prompt_builder", "decoder"):
        if not hasattr(planner, attr):
            problems.append(f"no attribute '{attr}'")
    for attr, methods in _REQUIRED.items():
        part = getattr(planner, attr, None)
        if part is None:
            continue
        problems += [f"{attr} has no method '{m}'" for m in methods if not callable(getattr(part, m, None))]
    if hasattr(planner, "prompt_builder") and not callable(planner.prompt_builder):
        problems.append("prompt_builder is not callable")
    if not callable(getattr(planner, "plan", None)):
        problems.append("no method 'plan(PlanningInput) -> Trajectory'")
    if problems:
        raise ValidationError(
            f"{type(planner).__name__} does not satisfy the geovla planner contract: " + "; ".join(problems)
        )


def input_frames(planner: object) -> tuple[float, ...]:
    """The frames ``planner`` reads (its ``input_frames``: seconds from t, the current image ``0.0`` last);
    ``(0.0,)`` for a planner that declares none. The data pipelines render or load earlier frames only for a
    planner whose frames include them."""
    frames = getattr(planner, "input_frames", CURRENT_FRAME)
    return check_input_frames(frames, type(planner).__name__)


def encode_frames(backbone: Backbone, frames: torch.Tensor, prompts: Sequence[str]) -> BackboneOutput:
    """F of ``frames`` ``(B, T, 3, H, W)`` (a planner's input frames in order, the current one last) and the
    prompts, every image through the backbone's own vision encoder (no other encoder).

    One frame: :meth:`Backbone.encode`. More: the backbone's :class:`MultiFrameBackbone` capability if it
    offers one, else each frame encoded with the prompt and the token sequences concatenated (valid tokens of
    each sample packed to the left), ``frame_ids`` the frame index of every token."""
    if frames.ndim != 5:
        raise ValidationError(f"encode_frames: expected frames (B, T, 3, H, W), got shape {tuple(frames.shape)}")
    if frames.shape[1] == 1:
        return backbone.encode(frames[:, 0], prompts)
    multi = getattr(backbone, "encode_frames", None)
    if callable(multi):
        out = multi(frames, prompts)
        if out.frame_ids is None or out.frame_ids.shape != out.attention_mask.shape:
            raise ValidationError(f"backbone {type(backbone).__name__}.encode_frames returned no frame_ids of shape "
                                  f"{tuple(out.attention_mask.shape)}")
        return out
    parts = [backbone.encode(frames[:, k], prompts) for k in range(frames.shape[1])]
    masks = [p.attention_mask.bool() for p in parts]
    hidden = torch.cat([p.hidden_states for p in parts], 1)
    mask = torch.cat(masks, 1)
    ids = torch.cat([torch.full_like(m, k, dtype=torch.long) for k, m in enumerate(masks)], 1)
    # valid tokens first (stable: frames in order), so the batch is right-padded as a single encode's
    order = torch.argsort((~mask).to(torch.int8), dim=1, stable=True)
    width = int(mask.sum(1).max())
    order = order[:, :width]
    gather = lambda t: torch.gather(t, 1, order)  # noqa: E731
    hidden = torch.gather(hidden, 1, order[..., None].expand(-1, -1, hidden.shape[-1]))
    return BackboneOutput(hidden, gather(mask.long()), frame_ids=gather(ids))


def images_to_tensor(images: np.ndarray | Sequence[np.ndarray]) -> torch.Tensor:
    """``(B, H, W, 3)`` uint8 RGB to ``(B, 3, H, W)`` float32 in [0, 1]."""
    arr = np.asarray(images)
    if arr.ndim == 3:
        arr = arr[None]
    if arr.ndim != 4 or arr.shape[-1] != 3:
        raise ValidationError(f"images must be (B, H, W, 3) RGB, got shape {arr.shape}")
    return torch.from_numpy(np.ascontiguousarray(arr)).permute(0, 3, 1, 2).float().div_(255.0)


def format_history(history: np.ndarray) -> str:
    """ReCogDrive's history lines: ``- t-3: (x, y, heading)`` oldest first."""
    m = len(history)
    return "\n".join(
        f"   - t-{m - 1 - i}: ({x:.2f}, {y:.2f}, {h:.2f})" for i, (x, y, h) in enumerate(np.asarray(history))
    )


_COMMAND_TEXT = {
    Command.LEFT: "TURN LEFT",
    Command.STRAIGHT: "GO STRAIGHT",
    Command.RIGHT: "TURN RIGHT",
    Command.UNKNOWN: "UNKNOWN",
}


class NavsimPromptBuilder:
    """The ReCogDrive-style driving prompt (velocity and acceleration go to the decoder, not the text)."""

    def __call__(self, history: np.ndarray, ego_state: EgoState, command: Command) -> str:
        return (
            "<image>\nAs an autonomous driving system, predict the vehicle's trajectory based on:\n"
            "1. Visual perception from front camera view\n"
            f"2. Historical motion context (last {len(history)} timesteps):\n{format_history(history)}\n"
            f"3. Active navigation command: [{_COMMAND_TEXT[Command.parse(command)]}]"
        )


def encode_inputs(backbone: Backbone, inputs: Sequence[PlanningInput], prompts: Sequence[str],
                  frames: Sequence[float] = CURRENT_FRAME, device: torch.device | str = "cpu") -> BackboneOutput:
    """F of planning inputs: :meth:`Backbone.encode` of the current images, or :func:`encode_frames` of the
    images at ``frames`` (a planner's :func:`input_frames`) when it reads earlier ones."""
    return encode_batch(backbone, stack_inputs(inputs, frames), prompts, device)


def encode_batch(backbone: Backbone, batch: dict[str, np.ndarray], prompts: Sequence[str],
                 device: torch.device | str = "cpu") -> BackboneOutput:
    """F of a :func:`~geovla_core.types.stack_inputs` batch: its ``frames`` when it has them, else its images."""
    if "frames" not in batch:
        return backbone.encode(images_to_tensor(batch["images"]).to(device), prompts)
    stacked = batch["frames"]  # (B, T, H, W, 3)
    b, t = stacked.shape[:2]
    images = images_to_tensor(stacked.reshape(b * t, *stacked.shape[2:])).to(device)
    return encode_frames(backbone, images.reshape(b, t, *images.shape[1:]), prompts)


class VLAPlanner(torch.nn.Module):
    """The reference composition of the three parts; any object with the same attributes works too."""

    #: the front images the planner reads, seconds from t (the current one, 0.0, last); a planner reading
    #: earlier frames too (DynVLA: (-1.0, 0.0)) overrides it, and only then do the pipelines supply them
    input_frames: tuple[float, ...] = CURRENT_FRAME

    def __init__(self, backbone: Backbone, decoder: ActionDecoder, prompt_builder: PromptBuilder | None = None):
        super().__init__()
        self.backbone = backbone
        self.decoder = decoder
        self.prompt_builder = prompt_builder or NavsimPromptBuilder()

    def prompts(self, inputs: Sequence[PlanningInput]) -> list[str]:
        return [self.prompt_builder(x.history, x.ego_state, x.command) for x in inputs]

    @torch.no_grad()
    def plan_batch(self, inputs: Sequence[PlanningInput]) -> list[Trajectory | InvalidPlan]:
        """One plan per input; a sample whose decoder output is non-finite gets an :class:`InvalidPlan`
        (counted invalid by the scorers), the others are planned normally."""
        batch = stack_inputs(inputs, input_frames(self))
        device = next(self.decoder.parameters()).device
        feats = encode_batch(self.backbone, batch, self.prompts(inputs), device)
        poses = self.decoder.predict(
            feats,
            torch.from_numpy(batch["history"]).to(device),
            torch.from_numpy(batch["ego_state"]).to(device),
            torch.from_numpy(batch["command"]).to(device),
        )
        return plans_from_poses(poses.detach().float().cpu().numpy(), self.decoder.interval_s)

    def plan(self, inputs: PlanningInput) -> Trajectory | InvalidPlan:
        """The planner's unchanged inference interface: one input, one trajectory (an :class:`InvalidPlan`
        where the decoder's output diverged)."""
        was_training = self.training
        self.eval()
        try:
            return self.plan_batch([inputs])[0]
        finally:
            self.train(was_training)
