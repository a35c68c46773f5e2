"""The shared planner tests of geovla_core.testing (registration, contract, save/load, stage 2, apply, default backbone)."""

from geovla_core.testing import PlannerTests


class TestDynvla(PlannerTests, plugin="geovla_plugin_dynvla.plugin", planner="dynvla", config={"d_model": 64, "num_layers": 2, "num_heads": 4}):
    pass
