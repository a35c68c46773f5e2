"""The module the ``geovla`` entry point names: registers the ``recogdrive`` planner."""

from __future__ import annotations

from geovla_core import hookimpl

from .planner_recogdrive import build_planner

geovla_api = ">=1.0,<2"


@hookimpl
def geovla_register_planners(register):
    register("recogdrive", build_planner,
             description="ReCogDrive-style planner: DiT diffusion decoder (DDIM, 5 steps) over the backbone's tokens")
