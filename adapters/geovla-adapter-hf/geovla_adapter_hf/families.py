"""The backbone families: LLaVA-style, Qwen2-VL / Qwen2.5-VL and InternVL (the ``transformers`` classes)."""

from __future__ import annotations

from typing import Any

import torch
import transformers

from .base import HFBackbone
from .images import (CLIP_MEAN, CLIP_STD, IMAGENET_MEAN, IMAGENET_STD, SIGLIP_MEAN, SIGLIP_STD, ImageSpec,
                     qwen_patchify, resize_normalise, spec_from_processor)


def _pair(v: Any) -> tuple[int, int]:
    return (int(v[0]), int(v[1])) if isinstance(v, (list, tuple)) else (int(v), int(v))


class LlavaBackbone(HFBackbone):
    """``LlavaForConditionalGeneration``: a CLIP or SigLIP vision tower, an MLP projector, a Llama/Qwen2 LLM."""

    family = "llava"
    model_class = transformers.LlavaForConditionalGeneration
    placeholder = "<image>"
    image_token = "<image>"
    vision_root = "model.vision_tower"

    def _vision_dim(self) -> int:
        layer = self.model.config.vision_feature_layer
        return int(self.model.config.vision_config.hidden_size) * (1 if isinstance(layer, int) else len(layer))

    def _drops_cls(self) -> bool:
        return self.model.config.vision_feature_select_strategy == "default"

    def _tokens_per_image(self) -> int:
        p = self.model.config.vision_config.patch_size
        n = (self.image_spec.height // p) * (self.image_spec.width // p)
        has_cls = self.model.config.vision_config.model_type.startswith("clip")
        return n + (1 if has_cls and not self._drops_cls() else 0) - (1 if self._drops_cls() and not has_cls else 0)

    def _vision_inputs(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"pixel_values": resize_normalise(images, self.image_spec, self.dtype, self.device)}

    def _token_grid(self) -> tuple[int, int]:
        p = self.model.config.vision_config.patch_size
        return self.image_spec.height // p, self.image_spec.width // p

    def _vision_tokens(self, images: torch.Tensor) -> torch.Tensor:
        layer = self.model.config.vision_feature_layer
        out = self.model.model.vision_tower(self._vision_inputs(images)["pixel_values"], output_hidden_states=True)
        layers = [layer] if isinstance(layer, int) else list(layer)
        feats = torch.cat([out.hidden_states[i] for i in layers], dim=-1)
        return feats[:, 1:] if self._drops_cls() else feats

    @classmethod
    def default_image_spec(cls, model_config: Any, processor: dict[str, Any]) -> ImageSpec:
        v = model_config.vision_config
        siglip = v.model_type.startswith("siglip")
        return spec_from_processor(processor, _pair(v.image_size), SIGLIP_MEAN if siglip else CLIP_MEAN,
                                   SIGLIP_STD if siglip else CLIP_STD)


class Qwen2VLBackbone(HFBackbone):
    """``Qwen2VLForConditionalGeneration``: a native-resolution ViT with a 2x2 patch merger, Qwen2 LLM, M-RoPE.

    Images are resized to the configured size (a multiple of ``patch_size * spatial_merge_size``), not
    to Qwen's dynamic resolution, so every image in a batch has the same number of tokens.
    """

    family = "qwen2-vl"
    model_class = transformers.Qwen2VLForConditionalGeneration
    placeholder = "<|image_pad|>"
    image_token = "<|image_pad|>"
    vision_root = "model.visual.blocks"
    lm_decoding = False
    lm_decoding_reason = "its M-RoPE gives continuation tokens 3-D positions, which lm_forward does not build"

    def _vcfg(self) -> Any:
        return self.model.config.vision_config

    def _vision_dim(self) -> int:
        return int(self._vcfg().hidden_size)

    def _tokens_per_image(self) -> int:
        v = self._vcfg()
        return (self.image_spec.height // v.patch_size) * (self.image_spec.width // v.patch_size) // v.spatial_merge_size**2

    def _vision_inputs(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        v = self._vcfg()
        x = resize_normalise(images, self.image_spec, self.dtype, self.device)
        flat, grid = qwen_patchify(x, v.patch_size, v.spatial_merge_size, v.temporal_patch_size)
        return {"pixel_values": flat, "image_grid_thw": grid}

    def _token_grid(self) -> tuple[int, int]:
        # the merger's output is in raster order over the merged grid (qwen_patchify orders merge windows so)
        v = self._vcfg()
        side = v.patch_size * v.spatial_merge_size
        return self.image_spec.height // side, self.image_spec.width // side

    def _extra_inputs(self, input_ids: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"mm_token_type_ids": (input_ids == self.image_token_id).to(torch.int)}

    def _vision_tokens(self, images: torch.Tensor) -> torch.Tensor:
        inputs = self._vision_inputs(images)
        out = self.model.model.visual(inputs["pixel_values"], grid_thw=inputs["image_grid_thw"])
        return out.pooler_output.reshape(images.shape[0], self._tokens_per_image(), -1)

    @classmethod
    def default_image_spec(cls, model_config: Any, processor: dict[str, Any]) -> ImageSpec:
        v = model_config.vision_config
        side = v.patch_size * v.spatial_merge_size * 16  # 448 for the released 14x2 models
        return spec_from_processor(processor, (side, side), CLIP_MEAN, CLIP_STD)


class Qwen25VLBackbone(Qwen2VLBackbone):
    """``Qwen2_5_VLForConditionalGeneration``: Qwen2-VL with windowed attention and a SwiGLU vision MLP."""

    family = "qwen2.5-vl"
    model_class = transformers.Qwen2_5_VLForConditionalGeneration

    def _vision_dim(self) -> int:
        return int(self._vcfg().out_hidden_size)


class InternVLBackbone(HFBackbone):
    """``InternVLForConditionalGeneration``: InternViT, pixel-shuffle projector, Qwen2/Llama LLM.

    One 448-pixel tile per image (InternVL's dynamic tiling is not used), matching a fixed-size front view.
    """

    family = "internvl"
    model_class = transformers.InternVLForConditionalGeneration
    placeholder = "<image>"
    image_token = "<IMG_CONTEXT>"
    vision_root = "model.vision_tower.encoder"

    def _vision_dim(self) -> int:
        return int(self.model.config.vision_config.hidden_size)

    def _tokens_per_image(self) -> int:
        ph, pw = _pair(self.model.config.vision_config.patch_size)
        r = self.model.config.downsample_ratio
        return int((self.image_spec.height // ph) * (self.image_spec.width // pw) * r * r)

    def _expand_placeholder(self, n: int) -> str:
        return "<img>" + self.image_token * n + "</img>"

    def _token_grid(self) -> tuple[int, int]:
        ph, pw = _pair(self.model.config.vision_config.patch_size)
        return self.image_spec.height // ph, self.image_spec.width // pw

    def _vision_inputs(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"pixel_values": resize_normalise(images, self.image_spec, self.dtype, self.device)}

    def _vision_tokens(self, images: torch.Tensor) -> torch.Tensor:
        layer = self.model.config.vision_feature_layer
        out = self.model.model.vision_tower(pixel_values=self._vision_inputs(images)["pixel_values"],
                                            output_hidden_states=layer != -1)
        feats = out.last_hidden_state if layer == -1 else out.hidden_states[layer]
        return feats[:, 1:] if self.model.config.vision_feature_select_strategy == "default" else feats

    @classmethod
    def default_image_spec(cls, model_config: Any, processor: dict[str, Any]) -> ImageSpec:
        return spec_from_processor(processor, _pair(model_config.vision_config.image_size), IMAGENET_MEAN,
                                   IMAGENET_STD)


FAMILIES: dict[str, type[HFBackbone]] = {
    cls.family: cls for cls in (LlavaBackbone, Qwen2VLBackbone, Qwen25VLBackbone, InternVLBackbone)
}
