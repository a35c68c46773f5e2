"""The built-in Geo-QA generators: five static categories from the map queries, five dynamic ones from
the scene's agents. Each has ``category``, ``kind`` and ``generate(scene, rng) -> QAPair | None``."""

from __future__ import annotations

from .base import QAGenerator
from .dynamic import AgentCountQA, ClosingAgentsQA, LeadVehicleQA, MotionQA, NearestAgentQA
from .geometry import GeometryQA
from .lateral import BoundaryQA, LaneQA
from .network import IntersectionQA, TopologyQA

__all__ = ["BUILTIN_GENERATORS", "QAGenerator", "builtin_generators"]

BUILTIN_GENERATORS: tuple[type[QAGenerator], ...] = (
    LaneQA, GeometryQA, IntersectionQA, BoundaryQA, TopologyQA,
    AgentCountQA, LeadVehicleQA, ClosingAgentsQA, NearestAgentQA, MotionQA,
)


def builtin_generators() -> list[QAGenerator]:
    """Fresh instances of the built-in generators, static categories first (paper order)."""
    return [cls() for cls in BUILTIN_GENERATORS]
