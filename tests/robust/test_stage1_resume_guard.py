"""Issue 18 item 8: stage-1 --resume refuses a changed config (naming the keys), and a truncated newest
checkpoint falls back to the previous kept one with a warning (the run still ends where a straight run does)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parents[1] / "recipe"))

from _stage1_toy import ToyBackbone, toy_config  # noqa: E402

from geovla_core.errors import GeovlaWarning  # noqa: E402
from geovla_core.recipe.checkpoint import CheckpointError, list_checkpoints  # noqa: E402
from geovla_core.recipe.stage1 import pretrain  # noqa: E402
from geovla_core.recipe.synthetic import make_synthetic_geoqa  # noqa: E402


@pytest.fixture(scope="module")
def data():
    return make_synthetic_geoqa(32, seed=1, height=32, width=32)


def _cfg(**kw):
    return toy_config(**{"max_steps": 6, "checkpoint_every": 2, **kw})


def test_resume_with_a_changed_config_is_refused(data, tmp_path):
    pretrain(ToyBackbone(seed=0), data, _cfg(max_steps=4), tmp_path)
    with pytest.raises(CheckpointError, match=r"another config \(max_steps, optim\.lr changed\)"):
        pretrain(ToyBackbone(seed=0), data, _cfg(**{"optim.lr": 1e-3}), tmp_path, resume=True)
    # logistics may change: how often to log, whether to show progress
    pretrain(ToyBackbone(seed=0), data, _cfg(max_steps=4, log_every=3), tmp_path, resume=True)


def test_truncated_newest_checkpoint_falls_back_with_a_warning(data, tmp_path):
    straight = pretrain(ToyBackbone(seed=0), data, _cfg(), tmp_path / "straight").backbone.state_dict()
    run = tmp_path / "run"
    pretrain(ToyBackbone(seed=0), data, _cfg(), run)
    kept = list_checkpoints(run / "checkpoints")
    assert [p.name for p in kept] == ["step-00000002.safetensors", "step-00000004.safetensors"]
    kept[-1].write_bytes(kept[-1].read_bytes()[:1000])  # cut short
    with pytest.warns(GeovlaWarning, match=r"step-00000004.*resuming from the previous kept checkpoint "
                                           r"step-00000002.safetensors \(step 2\)"):
        resumed = pretrain(ToyBackbone(seed=0), data, _cfg(), run, resume=True).backbone.state_dict()
    assert all(torch.equal(resumed[k], straight[k]) for k in straight)


def test_no_readable_checkpoint_is_a_clear_error(data, tmp_path):
    pretrain(ToyBackbone(seed=0), data, _cfg(), tmp_path)
    for p in list_checkpoints(tmp_path / "checkpoints"):
        p.write_bytes(b"\x10\x00\x00\x00garbage")
    with pytest.raises(CheckpointError, match="older one.*unreadable too.*start without resume"):
        pretrain(ToyBackbone(seed=0), data, _cfg(), tmp_path, resume=True)
