"""The planner: declarations only (save/load and the factory come from geovla_core.PretrainedPlanner)."""

from geovla_core import PretrainedPlanner

from .configuration_template import TemplateConfig
from .modeling_template import MLPDecoder


class TemplatePlanner(PretrainedPlanner):
    name = "template"
    config_class = TemplateConfig
    decoder_class = MLPDecoder
    default_backbone = {"backbone": "template-conv"}  # any registered backbone family (geovla plugins)
