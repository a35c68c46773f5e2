"""The worked example of a geovla planner plugin (read CONTRIBUTING.md alongside it).

Names are imported on first use, so loading the plugin (``geovla plugins``) imports no torch.
"""

from importlib import import_module
from typing import Any

_WHERE = {"MLPDecoder": "modeling_template", "TemplateConfig": "configuration_template",
          "TemplatePlanner": "planner_template", "TinyConvBackbone": "backbone", "build_backbone": "backbone"}
__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
