"""Image preprocessing in torch: what each family's Hugging Face image processor does, on a batch.

Backbones receive ``(B, 3, H, W)`` float images in [0, 1] (geovla's convention). The processors in
``transformers`` work on PIL/numpy images one at a time; doing the same resize and normalisation here
keeps the whole path in torch, on the model's device, batched.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import torch
import torch.nn.functional as F

from geovla_core import ValidationError

CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
SIGLIP_MEAN = (0.5, 0.5, 0.5)
SIGLIP_STD = (0.5, 0.5, 0.5)


@dataclass
class ImageSpec:
    """Target size and normalisation of the vision tower's input."""

    height: int
    width: int
    mean: tuple[float, float, float] = CLIP_MEAN
    std: tuple[float, float, float] = CLIP_STD
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"height": self.height, "width": self.width, "mean": list(self.mean), "std": list(self.std)}

    @classmethod
    def from_json(cls, obj: dict[str, Any]) -> "ImageSpec":
        return cls(int(obj["height"]), int(obj["width"]), tuple(obj["mean"]), tuple(obj["std"]))


def check_images(images: torch.Tensor) -> None:
    """Raise :class:`ValidationError` unless ``images`` is ``(B, 3, H, W)`` floating point in [0, 1]."""
    if not isinstance(images, torch.Tensor):
        raise ValidationError(f"images must be a torch.Tensor (B, 3, H, W), got {type(images).__name__}")
    if images.ndim != 4 or images.shape[1] != 3:
        raise ValidationError(f"images must have shape (B, 3, H, W), got {tuple(images.shape)}")
    if not images.is_floating_point():
        raise ValidationError(f"images must be float in [0, 1], got dtype {images.dtype}")
    if images.numel() and (images.min() < -1e-3 or images.max() > 1 + 1e-3):
        lo, hi = float(images.min()), float(images.max())
        raise ValidationError(f"images must lie in [0, 1] (got values in [{lo:.3f}, {hi:.3f}]); divide uint8 by 255")


def resize_normalise(images: torch.Tensor, spec: ImageSpec, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """Bilinear (antialiased) resize to the spec's size, then ``(x - mean) / std``."""
    check_images(images)
    x = images.to(device=device, dtype=torch.float32)
    if tuple(x.shape[-2:]) != (spec.height, spec.width):
        x = F.interpolate(x, size=(spec.height, spec.width), mode="bilinear", align_corners=False, antialias=True)
    mean = torch.tensor(spec.mean, device=device).view(1, 3, 1, 1)
    std = torch.tensor(spec.std, device=device).view(1, 3, 1, 1)
    return ((x - mean) / std).to(dtype)


def qwen_patchify(x: torch.Tensor, patch: int, merge: int, temporal: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Qwen2-VL's flat patch layout: ``(B*gh*gw, 3*temporal*patch*patch)`` and ``image_grid_thw`` ``(B, 3)``.

    The same reshape/permute as ``Qwen2VLImageProcessor.patchify`` (a still image is repeated over the
    temporal patch), so pretrained Qwen2-VL / Qwen2.5-VL weights see what they were trained on.
    """
    b, c, h, w = x.shape
    gh, gw = h // patch, w // patch
    if gh * patch != h or gw * patch != w or gh % merge or gw % merge:
        raise ValidationError(f"image size {h}x{w} must be a multiple of patch*merge = {patch * merge}")
    p = x.reshape(b, c, gh // merge, merge, patch, gw // merge, merge, patch)
    p = p.permute(0, 2, 5, 3, 6, 1, 4, 7)
    p = p.unsqueeze(6).expand(-1, -1, -1, -1, -1, -1, temporal, -1, -1)
    flat = p.reshape(b * gh * gw, c * temporal * patch * patch)
    grid = torch.tensor([[1, gh, gw]] * b, dtype=torch.long, device=x.device)
    return flat, grid


def read_preprocessor_config(path: str | Path) -> dict[str, Any]:
    """``preprocessor_config.json`` of a local model directory, or ``{}`` when there is none."""
    file = Path(path) / "preprocessor_config.json"
    if not file.is_file():
        return {}
    try:
        return json.loads(file.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValidationError(f"{file}: line {exc.lineno}: not valid JSON ({exc.msg})") from None


def spec_from_processor(cfg: dict[str, Any], default_size: tuple[int, int], mean: Sequence[float],
                        std: Sequence[float]) -> ImageSpec:
    """An :class:`ImageSpec` from an image processor's JSON (``size``, ``image_mean``, ``image_std``)."""
    size = cfg.get("size") or cfg.get("crop_size") or {}
    if isinstance(size, int):
        h = w = size
    elif "height" in size and "width" in size:
        h, w = int(size["height"]), int(size["width"])
    elif "shortest_edge" in size and "longest_edge" not in size:
        h = w = int(size["shortest_edge"])
    else:
        h, w = default_size
    return ImageSpec(h, w, tuple(cfg.get("image_mean", mean)), tuple(cfg.get("image_std", std)))
