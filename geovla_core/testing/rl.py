"""The shared RL test of a planner plugin: on six scenes of a bundled map, RL with geovla's PDM scorer as the
reward raises the mean PDMS of the plans an under-trained stage-2 planner samples there. Subclass it in one line::

    from geovla_core.testing import RLPlannerTests
    from my_package import build_planner

    class TestMyRL(RLPlannerTests, build=build_planner, config={"d_model": 32}, rl={"preset": "grpo"}):
        pass

``build`` builds the planner from a config dict (``backbone`` is set to a :class:`TinyBackbone`), ``config`` the
small decoder fields, ``rl`` overrides of the RL config (the preset, anchors), ``sample`` extra keyword
arguments of the decoder's ``rl_sample`` when measuring, ``stage2_steps`` how long stage 2 trains first.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
import pytest
import torch

from .helpers import TinyBackbone, decoder_inputs, torch_threads

__all__ = ["RLPlannerTests"]


class RLPlannerTests:
    build: ClassVar[Callable[[dict[str, Any]], Any]]
    config: ClassVar[dict[str, Any]] = {}
    rl: ClassVar[dict[str, Any]] = {}
    sample: ClassVar[dict[str, Any]] = {}
    stage2_steps: ClassVar[int] = 10
    min_gain: ClassVar[float] = 0.1  # mean PDMS of 16 samples per scene, in [0, 1]

    def __init_subclass__(cls, build: Callable[[dict[str, Any]], Any] | None = None,
                          config: dict[str, Any] | None = None, rl: dict[str, Any] | None = None,
                          sample: dict[str, Any] | None = None, stage2_steps: int | None = None,
                          **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if build is not None:
            cls.build = staticmethod(build)
        for name, value in (("config", config), ("rl", rl), ("sample", sample)):
            if value is not None:
                setattr(cls, name, dict(value))
        if stage2_steps is not None:
            cls.stage2_steps = stage2_steps

    @pytest.fixture
    def scenes(self, tmp_path_factory):
        from ..scenes.build import BuildConfig, build_dataset, bundled_map_files
        from ..scenes.dataset import SceneDataset
        from ..scoring.from_scene import scoring_scene
        from ..scoring.reward import PDMSReward

        out = tmp_path_factory.mktemp("rl_scenes")
        build_dataset(BuildConfig(maps=[bundled_map_files()[0]], n=6, include_logged=False, seed=0), out)
        ds = SceneDataset(out)
        scoring = [scoring_scene(ds.scene(i, load_image=False)) for i in range(len(ds))]
        return ds, [s.token for s in scoring], PDMSReward(scoring)

    def _sampled_pdms(self, planner, ds, tokens, reward, group: int = 16, seed: int = 123) -> float:
        x = decoder_inputs(planner, [ds[i].input for i in range(len(ds))])
        torch.manual_seed(seed)
        poses, _ = planner.decoder.rl_sample(*x, group=group, **self.sample)
        return float(reward([t for t in tokens for _ in range(group)], poses.numpy()).mean())

    @pytest.mark.slow
    def test_rl_raises_the_mean_pdms_of_sampled_plans(self, scenes, tmp_path):
        from ..recipe.rl import reinforce
        from ..recipe.stage2 import finetune

        ds, tokens, reward = scenes
        with torch_threads(1):  # restored afterwards: a bare set_num_threads(1) leaked into every later test
            torch.manual_seed(0)
            planner = type(self).build({"backbone": TinyBackbone().eval(), **self.config})
            finetune(planner, ds, {"max_steps": self.stage2_steps, "batch_size": 6, "progress": False, "device": "cpu",
                                   "optim": {"lr": 3e-3}, "save_planner": False}, tmp_path / "s2")
            before = self._sampled_pdms(planner, ds, tokens, reward)
            res = reinforce(planner, ds, lambda idx, poses: reward([tokens[i] for i in idx], poses),
                            {"steps": 20, "scenes_per_step": 6, "device": "cpu", "progress": False,
                             "optim": {"lr": 1e-2}, "save_planner": False, **self.rl}, tmp_path / "rl")
            after = self._sampled_pdms(planner, ds, tokens, reward)
            assert after > before + self.min_gain, (before, after)
            assert res.reward_samples_per_s > 0 and np.isfinite([r["loss"] for r in res.history]).all()
