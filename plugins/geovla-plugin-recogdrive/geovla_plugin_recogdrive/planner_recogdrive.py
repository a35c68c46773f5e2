"""The ReCogDrive planner: a backbone, the NAVSIM prompt and the diffusion decoder (save/load: the core's base)."""

from __future__ import annotations

from geovla_core import PretrainedPlanner

from .configuration_recogdrive import ReCogDriveConfig
from .modeling_recogdrive import ReCogDriveDecoder


class ReCogDrivePlanner(PretrainedPlanner):
    """``VLAPlanner`` with a :class:`ReCogDriveDecoder`; ``plan(PlanningInput) -> Trajectory`` unchanged."""

    name = "recogdrive"
    config_class = ReCogDriveConfig
    decoder_class = ReCogDriveDecoder
    default_backbone = {"backbone": "llava", "backbone_config": {"tiny": {"seed": 0}}}  # geovla-adapter-hf
    decoder: ReCogDriveDecoder


build_planner = ReCogDrivePlanner.from_config  # the registered factory (see plugin.py)
