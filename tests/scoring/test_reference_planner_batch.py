"""PDM-Closed planned for many scenes at once equals it planned scene by scene, bit for bit.

The batched generator steps all scenes' proposals together; a scene's rows must not see another scene's
paths, obstacles or red lights (the NAVSIM caches themselves are checked in geovla-plugin-nuplan's
test_raw_metric_cache.py).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import shapely

from geovla_core.scoring.engine import PreparedScene
from geovla_core.scoring.reference_planner import ProposalGenerator, plan_reference, plan_references, planning_inputs
from geovla_core.scoring.constants import ReferencePlannerConfig

from .conftest import road_scene, track


def _scenes():
    light = shapely.box(40.0, -1.75, 44.0, 1.75)  # a red light's lane connector on the ego lane, 40 m ahead
    cases = [
        ("free", 10.0, (), ()),
        ("parked", 8.0, (track("parked", "vehicle", 45.0, 0.0, 0.0),), ()),
        ("slow-lead", 12.0, (track("lead", "vehicle", 20.0, 0.0, 4.0),), ()),
        ("crossing", 9.0, (track("ped", "pedestrian", 25.0, -6.0, 0.0, 1.5),
                           track("cone", "traffic_cone", 30.0, 3.5, 0.0)), ()),
        ("late", 10.0, (track("late", "vehicle", 30.0, 0.0, 2.0, frames=range(12, 51)),), ()),
        ("red-light", 10.0, (track("oncoming", "vehicle", 80.0, 3.5, -8.0),), (light,)),
        ("light-and-lead", 10.0, (track("lead", "vehicle", 15.0, 0.0, 6.0),), (light,)),
    ]
    return [(PreparedScene.build(dataclasses.replace(road_scene(token=name, speed=v, tracks=tr),
                                                     reference_trajectory=None)), lights)
            for name, v, tr, lights in cases]


def test_batched_plans_equal_scene_by_scene_plans():
    scenes = _scenes()
    one_by_one = [plan_reference(p, red_lights=r) for p, r in scenes]
    batched = plan_references([p for p, _ in scenes], red_lights=[r for _, r in scenes])
    assert len(batched) == len(scenes)
    for (p, _), a, b in zip(scenes, one_by_one, batched):
        assert a.shape == b.shape == (51, 3)
        assert np.array_equal(a, b), p.scene.token
    # and in another order (a scene's rows do not depend on their place in the batch)
    reordered = plan_references([p for p, _ in scenes[::-1]], red_lights=[r for _, r in scenes[::-1]])
    assert all(np.array_equal(a, b) for a, b in zip(one_by_one[::-1], reordered))


def test_the_obstacles_change_the_plans():
    """The cases above are not free-road plans: leads, crossing objects and red lights are seen; an object
    first observed after t0 is not (PDM-Closed forecasts the objects of t0)."""
    scenes = _scenes()
    plans = plan_references([p for p, _ in scenes], red_lights=[r for _, r in scenes])
    free = plan_references([PreparedScene.build(dataclasses.replace(p.scene, tracks=())) for p, _ in scenes])
    changed = {p.scene.token for (p, _), a, b in zip(scenes, plans, free) if not np.array_equal(a, b)}
    assert changed == {"parked", "slow-lead", "crossing", "red-light", "light-and-lead"}
    # stopped before the red light (its near edge at x = 40; the ego's front is 4.049 m ahead of the rear axle)
    assert plans[5][-1, 0] + 4.049 < 40.0


def test_proposals_of_a_batch_are_each_scenes_own():
    scenes = _scenes()
    cfg = ReferencePlannerConfig()
    gen = ProposalGenerator([planning_inputs(p, cfg, red_lights=r) for p, r in scenes], cfg)
    assert gen.proposals.shape == (len(scenes), 15, 41, 11)
    for k, (p, r) in enumerate(scenes):
        alone = ProposalGenerator([planning_inputs(p, cfg, red_lights=r)], cfg)
        assert np.array_equal(alone.proposals[0], gen.proposals[k])
        assert np.array_equal(alone.lead[:, :41], gen.lead[15 * k:15 * (k + 1), :41])
