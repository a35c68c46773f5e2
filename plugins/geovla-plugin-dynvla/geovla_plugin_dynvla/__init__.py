"""geovla-plugin-dynvla: the DynVLA-style FAST-token planner for geovla.

Names are imported on first use (PEP 562), so loading the plugin (``geovla plugins``) imports no torch.
"""

from importlib import import_module
from typing import Any

_WHERE = {
    "DynVLAConfig": "configuration_dynvla", "DynVLADecoder": "modeling_dynvla", "DynVLAPlanner": "planner_dynvla",
    "build_planner": "planner_dynvla", "FASTActionTokenizer": "processing_dynvla",
    "synthetic_trajectories": "processing_dynvla",
}
__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
