"""Test fixtures: a tiny backbone (defined here, not one of geovla's) and a small planning dataset."""

from __future__ import annotations

import json
import zlib
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file
from torch import nn

from geovla_core import BackboneOutput, Command, EgoState, LoraTargets, PlanningInput, Trajectory

FAMILY = "recogdrive-test-tiny"


class TinyBackbone(nn.Module):
    """Conv tokens of the image + hashed-word tokens of the prompt; enough of the contract for planners."""

    def __init__(self, hidden_size: int = 32, vocab: int = 512):
        super().__init__()
        self.hidden_size = self.vision_feature_dim = self.text_feature_dim = hidden_size
        self.vocab = vocab
        self.conv = nn.Sequential(nn.Conv2d(3, 16, 4, 4), nn.GELU(), nn.Conv2d(16, hidden_size, 2, 2))
        self.embed = nn.Embedding(vocab, hidden_size)

    def _text(self, texts):
        rows = [[zlib.crc32(w.encode()) % self.vocab for w in t.split()] or [0] for t in texts]
        width = max(map(len, rows))
        ids = torch.zeros(len(rows), width, dtype=torch.long)
        mask = torch.zeros(len(rows), width, dtype=torch.long)
        for i, r in enumerate(rows):
            ids[i, : len(r)], mask[i, : len(r)] = torch.tensor(r), 1
        return self.embed(ids), mask

    def encode(self, images, prompts):
        vis = self.conv(images).flatten(2).transpose(1, 2)
        txt, mask = self._text(prompts)
        vmask = torch.ones(vis.shape[:2], dtype=torch.long)
        return BackboneOutput(torch.cat([vis, txt], 1), torch.cat([vmask, mask], 1))

    def pool_vision(self, images):
        return self.conv(images).flatten(2).mean(-1)

    def pool_text(self, texts):
        t, m = self._text(texts)
        return (t * m[..., None]).sum(1) / m.sum(1, keepdim=True)

    def qa_loss(self, images, questions, answers):
        return (self.pool_vision(images) - self.pool_text(answers)).pow(2).mean()

    def lora_targets(self):
        return LoraTargets(vision=["conv.0"], llm=[])

    def save_pretrained(self, directory):
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        save_file({k: v.contiguous() for k, v in self.state_dict().items()}, str(d / "model.safetensors"))
        (d / "geovla_backbone.json").write_text(json.dumps({"family": FAMILY, "hidden_size": self.hidden_size}))

    @classmethod
    def from_config(cls, config=None):
        config = dict(config or {})
        if config.get("pretrained"):
            info = json.loads((Path(config["pretrained"]) / "geovla_backbone.json").read_text())
            model = cls(info["hidden_size"])
            model.load_state_dict(load_file(str(Path(config["pretrained"]) / "model.safetensors")))
            return model
        return cls(config.get("hidden_size", 32))


def make_sample(rng: np.random.Generator) -> tuple[PlanningInput, Trajectory]:
    """Curvature set by the command, speed by the state; the image is tinted by the command too."""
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


@pytest.fixture
def dataset() -> list[tuple[PlanningInput, Trajectory]]:
    rng = np.random.default_rng(0)
    return [make_sample(rng) for _ in range(32)]


@pytest.fixture
def backbone() -> TinyBackbone:
    torch.manual_seed(0)
    return TinyBackbone().eval()


@pytest.fixture
def backbone_family():
    """Registers the tiny backbone family on the process-wide manager for the test's duration."""
    import types

    from geovla_core import hookimpl, register_plugin, unregister_plugin

    mod = types.ModuleType("recogdrive_test_backbone_plugin")
    mod.geovla_register_backbones = hookimpl(lambda register: register(FAMILY, TinyBackbone.from_config))
    name = register_plugin(mod, "recogdrive_test_backbone_plugin")
    yield FAMILY
    unregister_plugin(name)




@pytest.fixture(autouse=True)
def _one_thread():
    """Tiny models on a shared 2-core box run several times faster on one thread (no contention)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
