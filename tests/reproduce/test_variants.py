"""Table 2's decoder-side variants: HD-map polylines and lane labels from a real bundled map, extra tokens
read by an arbitrary decoder, trained through stage 2, planned through the unchanged interface."""

from __future__ import annotations

from importlib import util as _u
from pathlib import Path

import numpy as np
import pytest
import torch

from geovla_core import VLAPlanner
from geovla_core.recipe.stage2 import finetune
from geovla_core.testing import TinyBackbone, scene_dataset, torch_threads
from geovla_core.variants import add_variant
from geovla_core.variants.map_inputs import lane_labels, map_polylines

_spec = _u.spec_from_file_location("_stage2_parts_variants", Path(__file__).parents[1] / "recipe" / "test_stage2.py")
_parts = _u.module_from_spec(_spec)
_spec.loader.exec_module(_parts)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    return scene_dataset(tmp_path_factory.mktemp("scenes"), 12, split="train")


class TokenDecoder(_parts.Decoder):
    """Reads F through a mean over its tokens, so extra tokens change its output."""


def test_map_polylines_and_lane_labels_in_the_ego_frame(scenes):
    scene = scenes.scene(0, load_image=False)
    rmap = scene.load_map()
    polys, mask = map_polylines(rmap, scene.ego_pose, 40.0, 16, 6)
    assert polys.shape == (16, 6, 12) and mask.sum() >= 3
    valid = polys[mask > 0]
    assert np.all(np.linalg.norm(valid[..., :2], axis=-1) <= 1.0 + 1e-6)  # within the radius
    assert (valid[:, 0, 6] == 1).any(), "the ego lane is flagged"
    labels, ok = lane_labels(rmap, scene.ego_pose, np.array([5.0, 10.0, 20.0]))
    assert ok == 1.0
    assert np.all(np.diff(labels[:, 0]) > 0) and np.all(labels[:, 2] > 1.0)  # ahead, increasing, half widths
    assert abs(labels[0, 1]) < 3.0  # the ego lane starts near the ego


@pytest.mark.parametrize("variant", ["hdmap", "lanes"])
def test_a_variant_trains_in_stage2_and_plans(variant, scenes, tmp_path):
    with torch_threads(1):
        torch.manual_seed(0)
        base = VLAPlanner(TinyBackbone(16), TokenDecoder())
        planner = add_variant(base, variant, {"dim": 16}, [scenes])
        n_extra = sum(p.numel() for p in planner.decoder.module.parameters())
        assert n_extra > 0
        before = {k: v.clone() for k, v in planner.decoder.module.state_dict().items()}
        res = finetune(planner, scenes, {"epochs": 2, "batch_size": 4, "progress": False, "save_planner": False},
                       tmp_path / variant)
        assert res.trainable_parameters == n_extra + sum(p.numel() for p in base.decoder.parameters())
        changed = [k for k, v in planner.decoder.module.state_dict().items() if not torch.equal(v, before[k])]
        assert changed, "the variant's module did not train"
        inputs = [scenes[i].input for i in range(3)]
        plans = planner.plan_batch(inputs)
        assert len(plans) == 3 and all(np.isfinite(p.poses).all() for p in plans)
        assert np.allclose(planner.plan(inputs[0]).poses, plans[0].poses, atol=1e-4)


def test_a_variant_keeps_the_earlier_frames_of_the_planner_it_wraps(scenes, tmp_path):
    class Seen(TokenDecoder):
        def predict(self, features, *a):
            self.frame_ids = features.frame_ids
            return super().predict(features, *a)

    class TwoFrames(VLAPlanner):
        input_frames = (-1.0, 0.0)

    with torch_threads(1):
        torch.manual_seed(0)
        planner = add_variant(TwoFrames(TinyBackbone(16), Seen()), "lanes", {"dim": 16}, [scenes])
        assert planner.input_frames == (-1.0, 0.0)
        finetune(planner, scenes, {"max_steps": 2, "batch_size": 4, "progress": False, "save_planner": False},
                 tmp_path / "two")
        x = scenes.with_input_frames((-1.0, 0.0))[0].input
        assert np.isfinite(planner.plan(x).poses).all()
        ids = planner.decoder.inner.frame_ids
        assert ids is not None and set(ids.unique().tolist()) == {0, 1}
