"""geovla-plugin-dynvla: the DynVLA-style FAST-token planner for geovla."""

from .configuration_dynvla import DynVLAConfig
from .modeling_dynvla import DynVLADecoder
from .planner_dynvla import DynVLAPlanner, build_planner
from .processing_dynvla import FASTActionTokenizer, synthetic_trajectories

__all__ = ["DynVLAConfig", "DynVLADecoder", "DynVLAPlanner", "FASTActionTokenizer", "build_planner",
           "synthetic_trajectories"]
