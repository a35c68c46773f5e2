"""The module the ``geovla`` entry point names: registers the ``dynvla`` planner (torch is imported on first use)."""

from __future__ import annotations

from geovla_core import hookimpl, lazy_factory

geovla_api = ">=1.0,<2"


@hookimpl
def geovla_register_planners(register):
    register("dynvla", lazy_factory("geovla_plugin_dynvla.planner_dynvla:DynVLAPlanner.from_config"),
             description="DynVLA-style planner: FAST action tokens decoded autoregressively from the backbone")
