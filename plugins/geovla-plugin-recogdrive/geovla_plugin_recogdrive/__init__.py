"""geovla-plugin-recogdrive: the ReCogDrive-style diffusion planner for geovla.

Names are imported on first use (PEP 562), so loading the plugin (``geovla plugins``) imports no torch.
"""

from importlib import import_module
from typing import Any

_WHERE = {
    "ORIGINAL_OPTIM": "configuration_recogdrive", "TARGET_RANGES": "configuration_recogdrive", "ReCogDriveConfig": "configuration_recogdrive",
    "ReCogDriveDecoder": "modeling_recogdrive", "ReCogDrivePlanner": "planner_recogdrive",
    "build_planner": "planner_recogdrive", "TrajectoryNormalizer": "processing_recogdrive",
    "ego_status": "processing_recogdrive", "ReCogDrivePromptBuilder": "processing_recogdrive", "DDIMScheduler": "scheduling_recogdrive",
    "cosine_betas": "scheduling_recogdrive",
}
__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
