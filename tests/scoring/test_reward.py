"""PDMSReward: many plans per scene through the scorer's batch path, the same scores as PDMScorer.score."""

from __future__ import annotations

import numpy as np
import pytest

from geovla_core.scoring import PDMScorer
from geovla_core.scoring.reward import PDMSReward


@pytest.fixture(scope="module")
def scoring(tmp_path_factory):
    from geovla_core.scenes.build import BuildConfig, build_dataset, bundled_map_files
    from geovla_core.scenes.camera import CameraConfig
    from geovla_core.scenes.dataset import SceneDataset
    from geovla_core.scoring.from_scene import scoring_scene

    out = tmp_path_factory.mktemp("reward_scenes")
    maps = [p for p in bundled_map_files() if "simple_4way" in p.name]
    build_dataset(BuildConfig(maps=maps, n=3, seed=0, include_logged=False, camera=CameraConfig(height=16, width=32)),
                  out, overwrite=True)
    ds = SceneDataset(out, load_images=False)
    return [scoring_scene(ds.scene(i)) for i in range(len(ds))]


def test_groups_match_one_by_one_scoring_and_invalid_plans_score_zero(scoring):
    reward = PDMSReward(scoring)
    tokens = [s.token for s in scoring for _ in range(3)]
    rng = np.random.default_rng(0)
    poses = np.stack([s.expert_trajectory for s in scoring for _ in range(3)]) + rng.normal(0, 0.3, (9, 8, 3)) * [1, 1, 0.1]
    poses[4] = np.nan  # a diverged plan
    got = reward(tokens, poses)
    for i, (tok, p) in enumerate(zip(tokens, poses)):
        if i == 4:
            assert got[i] == 0.0
            continue
        scene = next(s for s in scoring if s.token == tok)
        want = PDMScorer().score([scene], {tok: p}).scenes[0].score
        assert got[i] == pytest.approx(want, abs=1e-12)
    assert reward.samples == 9 and reward.samples_per_s > 0
    with pytest.raises(KeyError, match="no scoring scene"):
        reward(["nope"], poses[:1])
