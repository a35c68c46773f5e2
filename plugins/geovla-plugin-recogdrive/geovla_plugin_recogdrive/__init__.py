"""geovla-plugin-recogdrive: the ReCogDrive-style diffusion planner for geovla."""

from .configuration_recogdrive import ORIGINAL_OPTIM, TARGET_RANGES, ReCogDriveConfig
from .modeling_recogdrive import ReCogDriveDecoder
from .planner_recogdrive import ReCogDrivePlanner, build_planner
from .processing_recogdrive import ReCogDrivePromptBuilder, TrajectoryNormalizer, ego_status
from .scheduling_recogdrive import DDIMScheduler, cosine_betas

__all__ = [
           "ORIGINAL_OPTIM",
           "TARGET_RANGES",
           "DDIMScheduler",
           "ReCogDriveConfig",
           "ReCogDriveDecoder",
           "ReCogDrivePlanner",
           "ReCogDrivePromptBuilder",
           "TrajectoryNormalizer",
           "build_planner",
           "cosine_betas",
           "ego_status",
]
