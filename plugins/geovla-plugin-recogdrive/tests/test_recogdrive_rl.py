"""DiffGRPO's preset (8 chains, std floor 0.04, 0.6^(K-k-1), clip 0.2) with geovla's PDM scorer as the reward
raises the mean PDMS of the plans the under-trained stage-2 planner samples on a few scenes. The BC anchor is
off here: on six scenes it holds the policy at the stage-2 one (tests/recipe/test_rl.py checks that it does)."""

from geovla_plugin_recogdrive import build_planner

from geovla_core.testing import RLPlannerTests


class TestReCogDriveDiffGRPO(RLPlannerTests, build=build_planner, rl={"preset": "diffgrpo", "bc_weight": 0.0},
                             sample={"std_floor": 0.04, "noise_clip": 5.0}, stage2_steps=20,
                             config={"d_model": 32, "num_layers": 2, "num_heads": 2}):
    pass
