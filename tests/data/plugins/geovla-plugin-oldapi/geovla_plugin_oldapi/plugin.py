"""Declares support for the pre-1.0 API only."""
from geovla_core import hookimpl

geovla_api = ">=0.1,<1.0"


@hookimpl
def geovla_register_planners(register):
    register("old-planner", lambda config=None: None)
