"""Table 2's geometry variants (HD-map encoder, lane-detection branch) as decoder-side options for any planner."""

from .modules import (
    VARIANTS,
    HDMapEncoder,
    LaneDetectionBranch,
    SceneLookup,
    VariantDecoder,
    VariantPlanner,
    add_variant,
)

__all__ = ["VARIANTS", "HDMapEncoder", "LaneDetectionBranch", "SceneLookup", "VariantDecoder", "VariantPlanner",
           "add_variant"]
