"""The paired two-way bootstrap and the qualitative figure's scene choice."""

from __future__ import annotations

import numpy as np

from geovla_core.reproduce.figures import is_turning_or_curved
from geovla_core.reproduce.runner import load_protocol, needed_runs
from geovla_core.reproduce.stats import paired_bootstrap, score_matrix
from geovla_core.types import Trajectory


def test_bootstrap_interval_brackets_the_mean_and_sees_a_clear_effect():
    rng = np.random.default_rng(0)
    clear = 0.05 + 0.02 * rng.standard_normal((3, 300))
    d, lo, hi = paired_bootstrap(clear, 500)
    assert lo <= d <= hi and lo > 0
    noise = 0.3 * rng.standard_normal((3, 300))
    d, lo, hi = paired_bootstrap(noise, 500)
    assert lo < 0 < hi


def test_seed_noise_widens_the_interval():
    scenes = 0.01 * np.random.default_rng(1).standard_normal(200)
    same = np.stack([scenes + 0.05] * 3)
    spread = np.stack([scenes + 0.05 + off for off in (-0.1, 0.0, 0.1)])
    w1 = np.diff(paired_bootstrap(same, 500)[1:])[0]
    w2 = np.diff(paired_bootstrap(spread, 500)[1:])[0]
    assert w2 > 5 * w1


def test_an_unscored_scene_counts_zero():
    m = score_matrix([{"a": 1.0, "b": float("nan")}, {"a": 0.5}], ["a", "b"])
    assert m.tolist() == [[1.0, 0.0], [0.5, 0.0]]


def test_protocol_has_three_seeds_and_shares_runs_across_tables():
    cfg = load_protocol()
    assert len(cfg.seeds) >= 3
    runs = needed_runs(["table1", "table3"], cfg)
    keys = [r.key for r in runs]
    assert len(keys) == len(set(keys))
    assert len(runs) == len(cfg.seeds) * (2 * 2 + 1)  # table 3 adds only DynVLA's dynamic rows


def test_only_turning_or_curved_experts_are_drawn():
    t = 0.5 * np.arange(1, 9)
    straight = Trajectory(np.column_stack([10 * t, 0 * t, 0 * t]), 0.5)
    turn = Trajectory(np.column_stack([10 * t, 0.2 * t**2, np.linspace(0, 0.6, 8)]), 0.5)
    assert not is_turning_or_curved(straight) and is_turning_or_curved(turn)


def test_a_complete_artefact_for_other_settings_is_never_deleted(tmp_path):
    import pytest

    from geovla_core.errors import ConfigError
    from geovla_core.reproduce.store import RunStore

    store = RunStore(tmp_path)
    built = []
    d = store.artefact("data/scenes", lambda p: built.append(p) or (p / "x").write_text("1"), {"n": 10})
    assert store.artefact("data/scenes", lambda p: built.append(p), {"n": 10}) == d and len(built) == 1
    with pytest.raises(ConfigError, match="n differ"):
        store.artefact("data/scenes", lambda p: built.append(p), {"n": 20})
    assert (d / "x").read_text() == "1"
    (d / ".complete.json").unlink()  # incomplete (killed mid-build): rebuilt
    store.artefact("data/scenes", lambda p: built.append(p), {"n": 20})
    assert len(built) == 2 and not (d / "x").exists()
