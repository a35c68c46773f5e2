"""The module the entry point names: the hook implementations that tell geovla what this plugin adds."""

from __future__ import annotations

from typing import Any

from geovla_core import VLAPlanner, hookimpl

from .backbone import TinyConvBackbone
from .decoder import MLPDecoder

geovla_api = ">=1.0,<2"  # the geovla core API versions this plugin works with


def build_backbone(config: dict[str, Any] | None = None) -> TinyConvBackbone:
    config = dict(config or {})
    return TinyConvBackbone(hidden_size=config.get("hidden_size", 64))


def build_planner(config: dict[str, Any] | None = None) -> VLAPlanner:
    """``config``: ``hidden_size`` (64), ``width`` (256), ``num_poses`` (8), ``interval_s`` (0.5), or a ready ``backbone``."""
    config = dict(config or {})
    backbone = config.get("backbone") or build_backbone(config)
    decoder = MLPDecoder(hidden_size=backbone.hidden_size, width=config.get("width", 256),
                         num_poses=config.get("num_poses", 8), interval_s=config.get("interval_s", 0.5))
    return VLAPlanner(backbone, decoder)


@hookimpl
def geovla_register_backbones(register):
    register("template-conv", build_backbone, description="trivial conv + hashed-words backbone (worked example)")


@hookimpl
def geovla_register_planners(register):
    register("template", build_planner, description="MLP planner over history, state, command (worked example)")
