"""The module the entry point names: the hook implementations that tell geovla what this plugin adds.

Factories are registered lazily (``lazy_factory``): listing plugins imports no torch.
"""

from geovla_core import hookimpl, lazy_factory

geovla_api = ">=1.0,<2"  # the geovla core API versions this plugin works with


@hookimpl
def geovla_register_backbones(register):
    register("template-conv", lazy_factory("geovla_plugin_template.backbone:build_backbone"),
             description="trivial conv + hashed-words backbone (worked example)")


@hookimpl
def geovla_register_planners(register):
    register("template", lazy_factory("geovla_plugin_template.planner_template:TemplatePlanner.from_config"),
             description="MLP planner over history, state, command (worked example)")
