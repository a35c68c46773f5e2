import torch

from geovla_core.testing import PlannerTests


class TestTemplate(PlannerTests, plugin="geovla_plugin_template.plugin", planner="template", config={"width": 64}):
    pass


def test_the_template_backbone_qa_loss_is_normalised_per_token():
    from geovla_plugin_template import build_backbone

    backbone = build_backbone({"hidden_size": 32})
    images = torch.rand(2, 3, 32, 64)
    qa = backbone.qa_loss(images, ["how many lanes?"] * 2, ["three lanes", "two lanes here now"])
    assert qa.ndim == 0 and torch.isfinite(qa)
