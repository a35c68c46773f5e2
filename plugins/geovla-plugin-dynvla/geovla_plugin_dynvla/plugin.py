"""The module the ``geovla`` entry point names: registers the ``dynvla`` planner."""

from __future__ import annotations

from geovla_core import hookimpl

from .planner_dynvla import build_planner

geovla_api = ">=1.0,<2"


@hookimpl
def geovla_register_planners(register):
    register("dynvla", build_planner,
             description="DynVLA-style planner: FAST action tokens decoded autoregressively from the backbone")
