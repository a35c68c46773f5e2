"""The worked example of a geovla planner plugin (read CONTRIBUTING.md alongside it)."""

from .backbone import TinyConvBackbone
from .decoder import MLPDecoder
from .plugin import build_planner

__all__ = ["MLPDecoder", "TinyConvBackbone", "build_planner"]
