"""NAVSIM v1.1's sub-metrics, one module each: NC, DAC, DDC, TTC, EP (progress) and comfort."""

from .collision import no_at_fault_collisions
from .comfort import comfort_signals, comfort_terms
from .dac import drivable_area_compliance
from .ddc import driving_direction_compliance
from .progress import raw_progress
from .ttc import time_to_collision

__all__ = [
    "comfort_signals", "comfort_terms", "drivable_area_compliance", "driving_direction_compliance",
    "no_at_fault_collisions", "raw_progress", "time_to_collision",
]
