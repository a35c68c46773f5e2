"""The helpers of :mod:`geovla_core.testing` (see there)."""

from __future__ import annotations

import json
import re
import types
import zlib
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch import nn

from ..hookspecs import hookimpl
from ..backbones import BACKBONE_FILE
from ..planner import BackboneOutput, LoraTargets, encode_batch, input_frames
from ..plugins import register_plugin, unregister_plugin
from ..types import Command, EgoState, PlanningInput, Trajectory, stack_inputs

__all__ = [
    "TINY_FAMILY", "TinyBackbone", "decoder_inputs", "planning_dataset", "planning_sample", "registered_backbone_family",
    "torch_threads",
]

TINY_FAMILY = "geovla-testing-tiny"
WEIGHTS_FILE = "model.safetensors"


class TinyBackbone(nn.Module):
    """Conv tokens of the image + hashed-word tokens of the prompt; enough of the contract for planners.

    ``conv`` (two strided convolutions, ``conv.0`` is the LoRA vision target) turns a 32x32 image into
    16 tokens; each prompt word is a token ``crc32(word) % vocab``. ``family`` is the registered backbone
    name written to ``geovla_backbone.json`` by :meth:`save_pretrained`.
    """

    def __init__(self, hidden_size: int = 32, vocab: int = 512, family: str = TINY_FAMILY):
        super().__init__()
        self.hidden_size = self.vision_feature_dim = self.text_feature_dim = hidden_size
        self.vocab = vocab
        self.family = family
        self.conv = nn.Sequential(nn.Conv2d(3, 16, 4, 4), nn.GELU(), nn.Conv2d(16, hidden_size, 2, 2))
        self.embed = nn.Embedding(vocab, hidden_size)

    def _text(self, texts: Sequence[str]) -> tuple[torch.Tensor, torch.Tensor]:
        rows = [[zlib.crc32(w.encode()) % self.vocab for w in t.split()] or [0] for t in texts]
        width = max(map(len, rows))
        ids = torch.zeros(len(rows), width, dtype=torch.long)
        mask = torch.zeros(len(rows), width, dtype=torch.long)
        for i, r in enumerate(rows):
            ids[i, : len(r)], mask[i, : len(r)] = torch.tensor(r), 1
        return self.embed(ids), mask

    def encode(self, images: torch.Tensor, prompts: Sequence[str]) -> BackboneOutput:
        vis = self.conv(images).flatten(2).transpose(1, 2)
        txt, mask = self._text(prompts)
        vmask = torch.ones(vis.shape[:2], dtype=torch.long)
        return BackboneOutput(torch.cat([vis, txt], 1), torch.cat([vmask, mask], 1))

    def pool_vision(self, images: torch.Tensor) -> torch.Tensor:
        return self.conv(images).flatten(2).mean(-1)

    def pool_text(self, texts: Sequence[str]) -> torch.Tensor:
        t, m = self._text(texts)
        return (t * m[..., None]).sum(1) / m.sum(1, keepdim=True)

    def qa_loss(self, images: torch.Tensor, questions: Sequence[str], answers: Sequence[str]) -> torch.Tensor:
        """A stand-in for an answer-token loss: pooled image features regressed onto pooled answer text."""
        return (self.pool_vision(images) - self.pool_text(answers)).pow(2).mean()

    def lora_targets(self) -> LoraTargets:
        return LoraTargets(vision=["conv.0"], llm=[])

    def save_pretrained(self, directory: str | Path) -> None:
        """Weights as ``model.safetensors`` and ``geovla_backbone.json`` naming the family."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        save_file({k: v.contiguous() for k, v in self.state_dict().items()}, str(d / WEIGHTS_FILE))
        meta = {"family": self.family, "hidden_size": self.hidden_size, "vocab": self.vocab}
        (d / BACKBONE_FILE).write_text(json.dumps(meta))

    @classmethod
    def from_config(cls, config: dict[str, Any] | None = None, family: str = TINY_FAMILY) -> TinyBackbone:
        """The backbone factory: ``{"pretrained": dir}`` loads a saved one, else ``hidden_size`` / ``vocab``."""
        config = dict(config or {})
        if config.get("pretrained"):
            root = Path(config["pretrained"])
            info = json.loads((root / BACKBONE_FILE).read_text())
            model = cls(info["hidden_size"], info.get("vocab", 512), info.get("family", family))
            model.load_state_dict(load_file(str(root / WEIGHTS_FILE)))
            return model
        return cls(config.get("hidden_size", 32), config.get("vocab", 512), family)


def planning_sample(rng: np.random.Generator) -> tuple[PlanningInput, Trajectory]:
    """One sample: curvature set by the command, speed by the state; the image is tinted by the command too.

    The ego drives a circular arc (yaw rate +-0.25 rad/s, or straight) at a speed in [2, 10) m/s for
    8 poses at 0.5 s; the history is 4 past poses straight behind; the image is 32x32 RGB.
    """
    command = Command(int(rng.integers(0, 3)))
    v = float(rng.uniform(2.0, 10.0))
    yaw_rate = {Command.LEFT: 0.25, Command.STRAIGHT: 0.0, Command.RIGHT: -0.25}[command]
    t = np.arange(1, 9) * 0.5
    h = yaw_rate * t
    if yaw_rate:
        x, y = v / yaw_rate * np.sin(h), v / yaw_rate * (1 - np.cos(h))
    else:
        x, y = v * t, np.zeros_like(t)
    past = np.arange(-3, 1) * 0.5
    history = np.stack([v * past, np.zeros(4), np.zeros(4)], 1)
    image = rng.integers(0, 40, (32, 32, 3)).astype(np.uint8)
    image[..., int(command)] += 150
    inp = PlanningInput(image=image, history=history, ego_state=EgoState((v, 0.0), (0.0, 0.0)), command=command)
    return inp, Trajectory(np.stack([x, y, h], 1))


def planning_dataset(n: int = 32, seed: int = 0) -> list[tuple[PlanningInput, Trajectory]]:
    """``n`` :func:`planning_sample` pairs drawn from ``numpy.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    return [planning_sample(rng) for _ in range(n)]


def scene_dataset(out: str | Path, n: int, seed: int = 0, map_name: str = "simple_4way", height: int = 32,
                  width: int = 64, **dataset_options: Any):
    """A small seeded dataset of generated planning scenes on one bundled map (name contains ``map_name``), built
    in ``out`` with a ``height`` x ``width`` front camera and opened as a
    :class:`~geovla_core.scenes.dataset.SceneDataset` (``dataset_options``, e.g. ``load_images=False``)."""
    from ..scenes.build import BuildConfig, build_dataset, bundled_map_files
    from ..scenes.camera import CameraConfig
    from ..scenes.dataset import SceneDataset

    maps = [m for m in bundled_map_files() if map_name in m.name]
    build_dataset(BuildConfig(maps=maps, n=n, seed=seed, include_logged=False,
                              camera=CameraConfig(height=height, width=width)), out, overwrite=True)
    return SceneDataset(out, **dataset_options)


@torch.no_grad()
def decoder_inputs(planner: Any, samples: Sequence[PlanningInput | tuple[PlanningInput, Trajectory]]
                   ) -> tuple[BackboneOutput, torch.Tensor, torch.Tensor, torch.Tensor]:
    """What ``planner.decoder`` takes for ``samples`` (planning inputs, or the ``(input, target)`` pairs of
    :func:`planning_dataset`): the backbone's features of the images and prompts (no gradient), then the
    history, ego state and command tensors."""
    inputs = [s if isinstance(s, PlanningInput) else s[0] for s in samples]
    b = stack_inputs(inputs, input_frames(planner))
    feats = encode_batch(planner.backbone, b, planner.prompts(inputs))
    return feats, torch.from_numpy(b["history"]), torch.from_numpy(b["ego_state"]), torch.from_numpy(b["command"])


@contextmanager
def registered_backbone_family(family: str = TINY_FAMILY,
                               factory: Callable[[dict[str, Any] | None], Any] | None = None) -> Iterator[str]:
    """Register ``factory`` (by default :meth:`TinyBackbone.from_config` for ``family``) as a backbone family
    on the process-wide plugin manager inside the block; yields ``family``."""
    if factory is None:
        def factory(config=None):
            return TinyBackbone.from_config(config, family)

    plugin_name = "geovla_testing_" + re.sub(r"\W", "_", family)
    mod = types.ModuleType(plugin_name)
    mod.geovla_register_backbones = hookimpl(lambda register: register(family, factory))
    name = register_plugin(mod, plugin_name)
    try:
        yield family
    finally:
        unregister_plugin(name)


@contextmanager
def torch_threads(n: int = 1) -> Iterator[None]:
    """Run the block with ``torch.set_num_threads(n)``, restoring the previous count afterwards."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)

