"""Shared parts of the recipe's command-line tests (finetune, rl, seeding): a planner that saves itself as a
registered plugin planner, its registration for one test, a few generated scenes, and a sibling test module's
parts. The suite runs with ``--import-mode=importlib``, so a test file imports this one as it imports
``_stage1_toy``: ``sys.path.insert(0, str(Path(__file__).parent))`` then ``from _cli_planner import ...``.
"""

from __future__ import annotations

import json
import types
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from importlib import util
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from geovla_core import VLAPlanner, hookimpl, register_plugin, unregister_plugin
from geovla_core.testing import TinyBackbone, scene_dataset

HERE = Path(__file__).parent


def sibling(filename: str, module_name: str) -> types.ModuleType:
    """The test module ``filename`` of this folder, loaded under ``module_name`` (its decoders and helpers)."""
    spec = util.spec_from_file_location(module_name, HERE / filename)
    module = util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class SavablePlanner(VLAPlanner):
    """A :class:`VLAPlanner` saved as the registered planner ``plugin``: ``weights.safetensors`` (the whole
    planner, or with ``decoder_only`` its decoder) and ``geovla_planner.json`` naming the planner."""

    def __init__(self, backbone: Any, decoder: Any, plugin: str, decoder_only: bool = False) -> None:
        super().__init__(backbone, decoder)
        self.plugin, self.decoder_only = plugin, decoder_only

    def _saved(self) -> torch.nn.Module:
        return self.decoder if self.decoder_only else self

    def save_pretrained(self, directory):
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        save_file({k: v.contiguous() for k, v in self._saved().state_dict().items()}, str(d / "weights.safetensors"))
        (d / "geovla_planner.json").write_text(json.dumps({"planner": self.plugin}))

    def load_weights(self, directory) -> None:
        self._saved().load_state_dict(load_file(str(Path(directory) / "weights.safetensors")))


def planner_factory(plugin: str, make_decoder: Callable[[], Any], *, decoder_only: bool = False,
                    seed: int | None = 0) -> Callable[[dict | None], SavablePlanner]:
    """The planner factory a plugin registers: ``TinyBackbone(16)`` + ``make_decoder()``, initialised after
    ``torch.manual_seed(seed)`` (``None``: from the global generator, unseeded, like a real plugin factory);
    ``config["pretrained"]`` loads a directory :meth:`SavablePlanner.save_pretrained` wrote."""

    def build(config: dict | None = None) -> SavablePlanner:
        config = dict(config or {})
        if seed is not None:
            torch.manual_seed(seed)
        planner = SavablePlanner(TinyBackbone(16), make_decoder(), plugin, decoder_only)
        if config.get("pretrained"):
            planner.load_weights(config["pretrained"])
        return planner

    return build


@contextmanager
def registered_planner(plugin: str, build: Callable[[dict | None], Any]) -> Iterator[None]:
    """``build`` registered as the planner ``plugin`` through the ordinary hook, inside the block only."""
    mod = types.ModuleType(f"{plugin.replace('-', '_')}_plugin")
    mod.geovla_register_planners = hookimpl(lambda register: register(plugin, build))
    name = register_plugin(mod, mod.__name__)
    try:
        yield
    finally:
        unregister_plugin(name)


def simple_scenes(out: Path, n: int) -> Path:
    """``n`` generated scenes (no logged traffic) on the bundled simple_4way map, 32x64 camera, seed 0."""
    scene_dataset(out, n)
    return out
