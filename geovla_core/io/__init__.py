"""Readers for foreign file formats that the core offers to plugins (public API).

* :mod:`.safe_pickle`: an unpickler that allows exactly the globals a format holds (NAVSIM / nuPlan /
  OpenScene pickles), maps each to a replacement, and refuses anything else naming the file and class.
"""

from __future__ import annotations

from .safe_pickle import (
    BUILTIN_GLOBALS,
    NUMPY_GLOBALS,
    PickleFormatError,
    PickleRefusedError,
    StandIn,
    safe_load,
    safe_loads,
    stand_in,
    stand_ins,
)

__all__ = [
    "BUILTIN_GLOBALS", "NUMPY_GLOBALS", "PickleFormatError", "PickleRefusedError", "StandIn", "safe_load", "safe_loads",
    "stand_in", "stand_ins",
]
