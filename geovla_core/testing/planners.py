"""The shared test suite of a planner plugin (as PEFT's common testers): subclass it in one line.

    from geovla_core.testing import PlannerTests

    class TestMyPlanner(PlannerTests, plugin="my_package.plugin", planner="mine", config={"width": 32}):
        pass

``plugin`` is the module holding the hook implementations (what the entry point names), ``planner`` the
registered name, ``config`` small decoder-config fields for CPU tests. The tests register the module
in-process (nothing installed is relied on), build the planner on :class:`~geovla_core.testing.TinyBackbone`
and check: registration (without importing torch), the planner contract and ``plan``, config errors naming
the field, save/load round trips (with the backbone passed, and found by its registered family), stage 2
training only the decoder with a falling loss, ``geovla_core.apply`` (both stages), and the default backbone
when the planner class declares one and its family is installed. Override a test to adapt or skip it.
"""

from __future__ import annotations

import subprocess
import sys
from typing import Any, ClassVar

import numpy as np
import pytest
import torch

from ..errors import ConfigError
from ..planner import check_planner
from ..plugins import GeovlaPluginManager, get_registry
from .helpers import TINY_FAMILY, TinyBackbone, planning_dataset, registered_backbone_family, torch_threads
from ..types import Trajectory

__all__ = ["PlannerTests"]


class PlannerTests:
    plugin: ClassVar[str]
    planner: ClassVar[str]
    config: ClassVar[dict[str, Any]] = {}
    stage2_epochs: ClassVar[int] = 40  # 80 steps on 32 synthetic samples: tiny decoders fall well below 0.7x their first loss

    def __init_subclass__(cls, plugin: str | None = None, planner: str | None = None,
                          config: dict[str, Any] | None = None, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if plugin is not None:
            cls.plugin = plugin
        if planner is not None:
            cls.planner = planner
        if config is not None:
            cls.config = dict(config)

    # ------------------------------------------------------------------ fixtures
    @pytest.fixture(autouse=True)
    def _one_thread(self):
        with torch_threads(1):
            yield

    @pytest.fixture
    def factory(self):
        """The registered factory, from the plugin module registered on a fresh manager (autoload off)."""
        import importlib

        manager = GeovlaPluginManager()
        manager.register(importlib.import_module(self.plugin), self.planner)
        assert manager.failures == [], [str(f) for f in manager.failures]
        return manager.registry("planner").get(self.planner)

    @pytest.fixture
    def tiny_backbone(self) -> TinyBackbone:
        torch.manual_seed(0)
        return TinyBackbone(family=TINY_FAMILY).eval()

    @pytest.fixture
    def samples(self):
        return planning_dataset(32, seed=0)

    def build(self, factory, backbone, **extra: Any):
        torch.manual_seed(0)
        return factory({"backbone": backbone, **self.config, **extra})

    # ------------------------------------------------------------------ tests
    def test_registers_through_its_hook_without_importing_torch(self):
        code = (f"import sys, {self.plugin} as p; names = []; "
                "p.geovla_register_planners(register=lambda n, f, description='': names.append(n)); "
                "print(names); print('torch' in sys.modules)")
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
        names, torch_loaded = out.stdout.split("\n")[:2]
        assert self.planner in names
        assert torch_loaded == "False", f"{self.plugin} imports torch when it registers (use geovla_core.lazy_factory)"

    def test_satisfies_the_contract_and_plans(self, factory, tiny_backbone, samples):
        planner = self.build(factory, tiny_backbone)
        check_planner(planner)
        traj = planner.plan(samples[0][0])
        assert isinstance(traj, Trajectory) and traj.poses.shape == (planner.decoder.num_poses, 3)
        assert np.isfinite(traj.poses).all()

    def test_an_unknown_config_field_is_named(self, factory, tiny_backbone):
        with pytest.raises(ConfigError, match="no_such_field"):
            self.build(factory, tiny_backbone, no_such_field=1)

    def test_save_and_load_give_the_same_plans(self, factory, tiny_backbone, samples, tmp_path):
        planner = self.build(factory, tiny_backbone)
        planner.save_pretrained(tmp_path / "p")
        again = factory({"pretrained": str(tmp_path / "p"), "backbone": tiny_backbone})
        np.testing.assert_allclose(again.plan(samples[1][0]).poses, planner.plan(samples[1][0]).poses, atol=1e-6)
        with registered_backbone_family(TINY_FAMILY):  # the saved backbone, found by its family name
            again = factory({"pretrained": str(tmp_path / "p")})
        np.testing.assert_allclose(again.plan(samples[1][0]).poses, planner.plan(samples[1][0]).poses, atol=1e-6)

    def test_stage2_trains_only_the_decoder(self, factory, tiny_backbone, samples, tmp_path):
        from ..recipe.stage2 import finetune

        planner = self.build(factory, tiny_backbone)
        frozen = {k: v.clone() for k, v in tiny_backbone.state_dict().items()}
        res = finetune(planner, samples, {"epochs": self.stage2_epochs, "batch_size": 16, "progress": False,
                                          "device": "cpu", "optim": {"lr": 5e-3}, "cache": {"enabled": True}},
                       tmp_path)
        assert all(torch.equal(v, frozen[k]) for k, v in tiny_backbone.state_dict().items())
        losses = [r["loss"] for r in res.history]
        assert np.mean(losses[-5:]) < 0.7 * np.mean(losses[:5]), losses
        assert res.planner_dir is not None
        loaded = factory({"pretrained": str(res.planner_dir), "backbone": tiny_backbone})
        np.testing.assert_allclose(loaded.plan(samples[0][0]).poses, planner.plan(samples[0][0]).poses, atol=1e-6)

    def test_geovla_apply_runs_both_stages(self, factory, tiny_backbone, samples, tmp_path):
        import geovla_core
        from ..recipe.synthetic import make_synthetic_geoqa

        planner = self.build(factory, tiny_backbone)
        config = {"pretrain": {"max_steps": 2, "device": "cpu", "progress": False, "tensorboard": False,
                               "checkpoint_every": 0, "data": {"batch_size": 4, "eval_size": 4}},
                  "finetune": {"max_steps": 2, "batch_size": 8, "device": "cpu", "progress": False}}
        out = geovla_core.apply(planner, config, qa_dataset=make_synthetic_geoqa(16, height=32, width=32),
                                plan_dataset=samples, output_dir=tmp_path)
        assert out is planner and np.isfinite(planner.plan(samples[0][0]).poses).all()

    def test_builds_and_plans_with_its_default_backbone(self, factory, samples):
        cls = getattr(getattr(factory, "resolve", lambda: factory)(), "__self__", None)
        default = getattr(cls, "default_backbone", None)
        if not default:
            pytest.skip(f"{self.planner} declares no default_backbone")
        if default.get("backbone") not in get_registry("backbone"):
            pytest.skip(f"the default backbone family {default.get('backbone')!r} is not installed")
        planner = factory(dict(self.config))
        assert np.isfinite(planner.plan(samples[0][0]).poses).all()
