"""The Table 2 variants as decoder-side options any planner can take (no plugin change):

    planner = add_variant(planner, "hdmap", {"radius": 40}, [train_scenes, eval_scenes])
    planner = add_variant(planner, "lanes", {"points": 8}, [train_scenes])

Both wrap the planner's own decoder in :class:`VariantDecoder`, which appends extra tokens to the
backbone's hidden states ``F`` before the decoder reads them (decoders cross-attend over ``F``'s tokens,
so they read the extra ones too), and trains the extra module with the decoder in stage 2:

* ``hdmap`` (:class:`HDMapEncoder`): the scene's map is queried at inference around the ego
  (:func:`~geovla_core.variants.map_inputs.map_polylines`) and each polyline becomes one token
  (a PointNet: per-point MLP, max over points).
* ``lanes`` (:class:`LaneDetectionBranch`): an online head with its own small convolutional camera
  encoder predicts the ego lane ahead from the image alone; it is trained on map labels
  (:func:`~geovla_core.variants.map_inputs.lane_labels`) with an auxiliary loss added to the planner's
  loss, and the decoder reads its predictions, embedded as one token per station, at inference. No map
  is read at inference.

Stage 2 finds the per-sample inputs through ``decoder.side_inputs(samples)`` and hands them to the
decoder as ``BackboneOutput.side``; at inference :class:`VariantPlanner` computes them per call.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch
from torch import nn

from ..errors import ConfigError, ValidationError
from ..planner import BackboneOutput, VLAPlanner, encode_batch, images_to_tensor, input_frames
from ..types import InvalidPlan, PlanningInput, Trajectory, plans_from_poses, stack_inputs
from .map_inputs import POLYLINE_FEATURES, lane_labels, map_polylines

VARIANTS = ("hdmap", "lanes")


# ---------------------------------------------------------------------------------------- modules
class HDMapEncoder(nn.Module):
    """Polylines ``(B, M, P, 2 + F)`` to ``(B, M, d_h)`` tokens (PointNet-style)."""

    def __init__(self, out_dim: int, dim: int = 64):
        super().__init__()
        self.point = nn.Sequential(nn.Linear(2 + POLYLINE_FEATURES, dim), nn.GELU(), nn.Linear(dim, dim), nn.GELU())
        self.out = nn.Sequential(nn.Linear(dim, dim), nn.GELU(), nn.Linear(dim, out_dim))

    def forward(self, side: Mapping[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        x = self.point(side["polylines"]).amax(dim=2)
        return self.out(x), side["polyline_mask"], None


class LaneDetectionBranch(nn.Module):
    """Camera image ``(B, 3, H, W)`` -> predicted ego lane ahead ``(B, K, 3)`` -> ``(B, K, d_h)`` tokens;
    with labels in ``side`` also the auxiliary lane loss (smooth L1 on the ego-frame points, metres/10)."""

    def __init__(self, out_dim: int, points: int = 8, dim: int = 64):
        super().__init__()
        self.points = points
        chans = [3, 16, 32, 64, dim]
        layers: list[nn.Module] = []
        for a, b in zip(chans[:-1], chans[1:]):
            layers += [nn.Conv2d(a, b, 3, stride=2, padding=1), nn.GroupNorm(4, b), nn.GELU()]
        self.encoder = nn.Sequential(*layers, nn.AdaptiveAvgPool2d((2, 4)), nn.Flatten())
        self.head = nn.Sequential(nn.Linear(dim * 8, 2 * dim), nn.GELU(), nn.Linear(2 * dim, points * 3))
        self.embed = nn.Linear(3, out_dim)
        self.station = nn.Parameter(torch.zeros(points, out_dim))

    def forward(self, side: Mapping[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        images = side["images"].float().div(255.0) if side["images"].dtype == torch.uint8 else side["images"]
        pred = self.head(self.encoder(images)).view(-1, self.points, 3)
        tokens = self.embed(pred) + self.station
        mask = torch.ones(tokens.shape[:2], device=tokens.device)
        aux = None
        if "lane_labels" in side:
            valid = side["lane_valid"].to(pred.dtype).view(-1, 1, 1)
            err = nn.functional.smooth_l1_loss(pred, side["lane_labels"] / 10.0, reduction="none") * valid
            aux = err.sum() / (valid.sum() * pred.shape[1] * pred.shape[2]).clamp_min(1.0)
        return tokens, mask, aux


# ---------------------------------------------------------------------------------------- decoder
class VariantDecoder(nn.Module):
    """The planner's own decoder reading ``F`` plus the variant's tokens; its loss plus the variant's aux loss."""

    def __init__(self, inner: nn.Module, module: nn.Module, side_fn: Callable[[Sequence[Any], bool], dict[str, torch.Tensor]],
                 aux_weight: float = 1.0):
        super().__init__()
        self.inner, self.module, self._side_fn, self.aux_weight = inner, module, side_fn, float(aux_weight)
        self.num_poses, self.interval_s = inner.num_poses, inner.interval_s

    def side_inputs(self, samples: Sequence[Any]) -> dict[str, torch.Tensor]:
        """Training inputs of the variant for dataset items (``.input`` / ``.scene``), labels included."""
        return self._side_fn(samples, True)

    def inference_inputs(self, inputs: Sequence[PlanningInput]) -> dict[str, torch.Tensor]:
        return self._side_fn(inputs, False)

    def augment(self, features: BackboneOutput) -> tuple[BackboneOutput, torch.Tensor | None]:
        side = getattr(features, "side", None)
        if not side:
            raise ValidationError(f"{type(self.module).__name__}: the decoder got no side inputs; train it with "
                                  f"geovla's stage 2 and plan through VariantPlanner")
        hs = features.hidden_states
        tokens, mask, aux = self.module({k: v.to(hs.device) for k, v in side.items()})
        ids = features.frame_ids  # the variant's tokens count as the current frame's (the last input frame)
        if ids is not None:
            ids = torch.cat([ids, ids.max().clamp_min(0).expand(*mask.shape).to(ids.dtype)], 1)
        return BackboneOutput(torch.cat([hs, tokens.to(hs.dtype)], 1),
                              torch.cat([features.attention_mask, mask.to(features.attention_mask.dtype)], 1),
                              frame_ids=ids), aux

    def predict(self, features, history, ego_state, command):
        return self.inner.predict(self.augment(features)[0], history, ego_state, command)

    def loss(self, features, history, ego_state, command, target):
        aug, aux = self.augment(features)
        loss = self.inner.loss(aug, history, ego_state, command, target)
        return loss if aux is None else loss + self.aux_weight * aux


class VariantPlanner(VLAPlanner):
    """The planner with a :class:`VariantDecoder`: same ``plan`` interface, side inputs computed per call."""

    def __init__(self, planner: Any, decoder: VariantDecoder):
        super().__init__(planner.backbone, decoder, planner.prompt_builder)
        self._inner_prompts = getattr(planner, "prompts", None)
        self.input_frames = input_frames(planner)  # the wrapped planner's frames (e.g. DynVLA's t - 1 s)

    def prompts(self, inputs: Sequence[PlanningInput]) -> list[str]:
        return self._inner_prompts(inputs) if callable(self._inner_prompts) else super().prompts(inputs)

    @torch.no_grad()
    def plan_batch(self, inputs: Sequence[PlanningInput]) -> list[Trajectory | InvalidPlan]:
        batch = stack_inputs(inputs, self.input_frames)
        device = next(self.decoder.parameters()).device
        feats = encode_batch(self.backbone, batch, self.prompts(inputs), device)
        feats = dataclasses.replace(feats, side=self.decoder.inference_inputs(inputs))
        poses = self.decoder.predict(feats, torch.from_numpy(batch["history"]).to(device),
                                     torch.from_numpy(batch["ego_state"]).to(device),
                                     torch.from_numpy(batch["command"]).to(device))
        return plans_from_poses(poses.detach().float().cpu().numpy(), self.decoder.interval_s)


# ---------------------------------------------------------------------------------------- side inputs
class SceneLookup:
    """Scene token -> (scene dataset, index), to query a scene's map at inference (HD-map encoder)."""

    def __init__(self, datasets: Sequence[Any]):
        self.index: dict[str, tuple[Any, int]] = {}
        for ds in datasets:
            for i in range(len(ds)):
                self.index.setdefault(ds.scene(i, load_image=False).token, (ds, i))

    def scene(self, token: str | None) -> Any:
        if token not in self.index:
            raise ValidationError(f"HD-map encoder: no map known for scene {token!r} (pass its dataset to add_variant)")
        ds, i = self.index[token]
        return ds.scene(i, load_image=False)


def _scene_of(item: Any, lookup: SceneLookup | None) -> Any:
    scene = getattr(item, "scene", None)
    if scene is not None:
        return scene
    if lookup is None:
        raise ValidationError("the variant needs each sample's scene (a SceneDataset item)")
    return lookup.scene(getattr(item, "token", None))


def _input_of(item: Any) -> PlanningInput:
    return item if isinstance(item, PlanningInput) else item.input


def add_variant(planner: Any, name: str, config: Mapping[str, Any] | None = None,
                datasets: Sequence[Any] = ()) -> VariantPlanner:
    """``planner`` with Table 2's ``name`` variant (``hdmap`` or ``lanes``) on its decoder; ``datasets``: the
    scene datasets whose maps the HD-map encoder may be asked about at inference."""
    cfg = dict(config or {})
    out_dim = int(planner.backbone.hidden_size)
    if name == "hdmap":
        radius, m, p = float(cfg.get("radius", 40.0)), int(cfg.get("max_polylines", 24)), int(cfg.get("points", 10))
        lookup = SceneLookup(datasets)

        def side(items: Sequence[Any], training: bool) -> dict[str, torch.Tensor]:
            polys, masks = zip(*(map_polylines((s := _scene_of(it, lookup)).load_map(), s.ego_pose, radius, m, p)
                                 for it in items))
            return {"polylines": torch.from_numpy(np.stack(polys)), "polyline_mask": torch.from_numpy(np.stack(masks))}

        module: nn.Module = HDMapEncoder(out_dim, int(cfg.get("dim", 64)))
    elif name == "lanes":
        k = int(cfg.get("points", 8))
        stations = np.linspace(40.0 / k, 40.0, k)

        def side(items: Sequence[Any], training: bool) -> dict[str, torch.Tensor]:
            images = images_to_tensor(np.stack([_input_of(it).image for it in items]))
            out = {"images": images}
            if training:
                labels, valid = zip(*(lane_labels((s := _scene_of(it, None)).load_map(), s.ego_pose, stations)
                                      for it in items))
                out["lane_labels"] = torch.from_numpy(np.stack(labels))
                out["lane_valid"] = torch.tensor(valid, dtype=torch.float32)
            return out

        module = LaneDetectionBranch(out_dim, k, int(cfg.get("dim", 64)))
    else:
        raise ConfigError(f"unknown geometry variant {name!r}; known: {', '.join(VARIANTS)}")
    decoder = VariantDecoder(planner.decoder, module, side, float(cfg.get("loss_weight", 1.0)))
    return VariantPlanner(planner, decoder)
