"""geovla: geometry-aware pretraining for vision-language-action driving planners (Geo-VLA).

Public API (what plugins may import)::

    from geovla_core import hookimpl, apply, get_registry
    from geovla_core import PlanningInput, EgoState, Command, Trajectory, InvalidPlan
    from geovla_core import Backbone, BackboneOutput, PromptBuilder, ActionDecoder, Planner, VLAPlanner
    from geovla_core import PretrainedPlanner, DecoderConfig   # subclass these to write a planner plugin
    from geovla_core import lazy_factory                       # register a factory without importing it
    from geovla_core import saving     # a planner's local on-disk format (save_planner, read_planner, ...)
    from geovla_core import resolve_backbone                   # a config's 'backbone' entry to an object
    from geovla_core import LanguageModelBackbone, require_lm_decoding  # optional: the LLM decodes (VLM decoding)
    from geovla_core import input_frames, encode_inputs, MultiFrameBackbone  # planners reading earlier frames
    from geovla_core.io import safe_load, stand_ins, NUMPY_GLOBALS  # allow-listed reading of foreign pickles

Names that need torch (the planner contract, the planner base class, the on-disk format in
:mod:`geovla_core.saving`, the recipe) are imported on first use (PEP 562), so
``import geovla_core`` and commands that need no model (``geovla plugins``, ``geovla map``) stay fast.
"""

from __future__ import annotations

from typing import Any

from .errors import (
    ConfigError,
    DatasetError,
    GeovlaError,
    MapError,
    PluginError,
    RegistrationError,
    TrajectoryError,
    UnknownNameError,
    ValidationError,
)
from .hookspecs import hookimpl
from .plugins import get_plugin_manager, get_registry, lazy_factory, register_plugin, unregister_plugin
from .types import (CURRENT_FRAME, Command, EgoState, InvalidPlan, PlanningInput, Trajectory, check_input_frames,
                    plans_from_poses, stack_inputs)
from .version import API_VERSION, __version__

__all__ = [
    "API_VERSION", "ActionDecoder", "Backbone", "BackboneOutput", "CURRENT_FRAME", "Command", "ConfigError", "DatasetError",
    "DecoderConfig", "EgoState", "GeovlaError", "InvalidPlan", "LanguageModelBackbone", "LoraTargets", "MapError", "MultiFrameBackbone",
    "NavsimPromptBuilder", "Planner",
    "PlanningInput", "PluginError", "PretrainedPlanner", "PromptBuilder", "RegistrationError", "Trajectory",
    "TrajectoryError", "UnknownNameError", "VLAPlanner", "ValidationError", "__version__", "apply",
    "check_input_frames", "check_planner", "encode_batch", "encode_frames", "encode_inputs", "get_plugin_manager", "get_registry",
    "hookimpl", "images_to_tensor", "input_frames", "lazy_factory",
    "load_decoder_state", "plans_from_poses", "read_planner", "register_plugin", "require_lm_decoding",
    "resolve_backbone", "save_planner", "saved_planner_backbone", "stack_inputs", "unregister_plugin",
]


_PLANNER_NAMES = {
    "ActionDecoder", "Backbone", "BackboneOutput", "LoraTargets", "NavsimPromptBuilder", "Planner",
    "PromptBuilder", "VLAPlanner", "check_planner", "images_to_tensor", "MultiFrameBackbone", "encode_batch", "encode_frames",
    "encode_inputs", "input_frames",
}
_SAVING_NAMES = {"load_decoder_state", "plans_from_poses", "read_planner", "save_planner", "saved_planner_backbone"}
_PRETRAINED_NAMES = {"DecoderConfig", "PretrainedPlanner"}
_BACKBONE_NAMES = {"LanguageModelBackbone", "require_lm_decoding", "resolve_backbone"}


def __getattr__(name: str) -> Any:
    if name in _PLANNER_NAMES:
        from . import planner

        return getattr(planner, name)
    if name in _SAVING_NAMES or name in _PRETRAINED_NAMES or name in _BACKBONE_NAMES:
        from importlib import import_module

        module = "saving" if name in _SAVING_NAMES else "pretrained" if name in _PRETRAINED_NAMES else "backbones"
        return getattr(import_module(f".{module}", __name__), name)  # not ``from . import x``: that re-enters here
    if name == "apply":
        from .recipe.apply import apply

        return apply
    raise AttributeError(f"module 'geovla_core' has no attribute {name!r}")
