"""Helpers for tests of geovla and of plugins written for it (planners, backbones, decoders).

Nothing here is used at run time; ``import geovla_core`` does not import it (it needs torch)::

    from geovla_core.testing import TinyBackbone, decoder_inputs, planning_dataset, registered_backbone_family, torch_threads

- :class:`TinyBackbone`: a pure-torch backbone satisfying the :class:`~geovla_core.Backbone` protocol
  (``encode``, ``pool_vision``, ``pool_text``, ``qa_loss``, ``lora_targets``) that saves and loads itself
  in the backbone directory format :mod:`geovla_core.backbones` reads (``geovla_backbone.json`` + safetensors).
- :func:`planning_dataset`: synthetic ``(PlanningInput, Trajectory)`` pairs whose trajectory a decoder
  can learn from the command and the ego speed (and whose image is tinted by the command).
- :func:`scene_dataset`: a small seeded dataset of generated planning scenes on one bundled map.
- :func:`decoder_inputs`: what a planner's decoder takes for a batch of inputs (the frozen backbone's features,
  history, ego state, command), for tests that drive a decoder directly.
- :func:`registered_backbone_family`: registers ``TinyBackbone`` under a family name on the process-wide
  plugin manager for the duration of a ``with`` block (so ``{"backbone": family}`` configs resolve).
- :func:`torch_threads`: run a block on ``n`` torch threads; tiny models on a small shared machine are
  several times faster on one thread (no contention). In a conftest::

      @pytest.fixture(autouse=True)
      def _one_thread():
          with torch_threads(1):
              yield

- :class:`PlannerTests`: the shared test suite of a planner plugin, run with one line
  (``class TestMine(PlannerTests, plugin="pkg.plugin", planner="mine"): pass``; see CONTRIBUTING.md).
- :class:`RLPlannerTests`: the shared RL test (RL with the PDM reward raises the sampled plans' PDMS on a few
  scenes) for planners whose decoder exposes ``rl_sample``.

Ready-made pytest fixtures over these (``dataset``, ``backbone``, ``backbone_family``, one torch thread)
are in :mod:`geovla_core.testing_fixtures`.
"""

from typing import Any

from .helpers import (TINY_FAMILY, WEIGHTS_FILE, TinyBackbone, decoder_inputs, planning_dataset, planning_sample,
                      registered_backbone_family, scene_dataset, torch_threads)

__all__ = ["PlannerTests", "RLPlannerTests", "TINY_FAMILY", "TinyBackbone", "WEIGHTS_FILE", "decoder_inputs", "planning_dataset", "planning_sample",
           "registered_backbone_family", "scene_dataset", "torch_threads"]


def __getattr__(name: str) -> Any:
    # the shared planner test suite needs pytest: imported when asked for
    if name == "PlannerTests":
        from .planners import PlannerTests

        return PlannerTests
    if name == "RLPlannerTests":
        from .rl import RLPlannerTests

        return RLPlannerTests
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
