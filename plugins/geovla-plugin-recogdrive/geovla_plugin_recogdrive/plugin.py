"""The module the ``geovla`` entry point names: registers the ``recogdrive`` planner (torch is imported on first use)."""

from __future__ import annotations

from geovla_core import hookimpl, lazy_factory

geovla_api = ">=1.0,<2"


@hookimpl
def geovla_register_planners(register):
    register("recogdrive", lazy_factory("geovla_plugin_recogdrive.planner_recogdrive:ReCogDrivePlanner.from_config"),
             description="ReCogDrive-style planner: DiT diffusion decoder (DDIM, 5 steps) over the backbone's tokens")
