"""GRPO (DynVLA's RFT: 8 samples, clip 0.2, KL 1e-3 to the stage-2 policy) with geovla's PDM scorer as the
reward raises the mean PDMS of the plans the under-trained stage-2 planner samples on a few scenes."""

from geovla_plugin_dynvla import build_planner

from geovla_core.testing import RLPlannerTests


class TestDynVLAGRPO(RLPlannerTests, build=build_planner, rl={"preset": "grpo"}, stage2_steps=10,
                     config={"d_model": 32, "num_layers": 2, "num_heads": 2, "ffn_dim": 64}):
    pass
