"""geovla_core.saving (a planner's on-disk format) and geovla_core.backbones (backbone resolution), with a decoder written only here and
the tiny backbone of geovla_core.testing (registered as a family for the test)."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys

import pytest
import torch
from safetensors import safe_open
from torch import nn

import geovla_core
from geovla_core import ConfigError, ValidationError, backbones, saving
from geovla_core.testing import TinyBackbone, registered_backbone_family

FAMILY = "saving-test-backbone"


class TinyDecoder(nn.Module):
    def __init__(self, feature_dim: int, width: int = 5):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(feature_dim, width), nn.Tanh(), nn.Linear(width, 24))


@pytest.fixture
def family():
    with registered_backbone_family(FAMILY) as name:
        yield name


@pytest.fixture
def saved(tmp_path):
    torch.manual_seed(0)
    backbone, decoder = TinyBackbone(8, vocab=16, family=FAMILY), TinyDecoder(8)
    out = saving.save_planner(tmp_path / "p", "toy", {"width": 5}, decoder, backbone,
                           extra_files={"notes.txt": b"extra"})
    return out, backbone, decoder


def test_round_trip_through_the_registry(saved, family):
    out, backbone, decoder = saved
    info, state, backbone_dir = saving.read_planner(out, "toy")
    assert info["planner"] == "toy" and info["format_version"] == saving.FORMAT_VERSION
    assert info["decoder"] == {"width": 5} and info["feature_dim"] == 8 and info["geovla_core"] == geovla_core.__version__
    assert backbone_dir == out / "backbone" and (out / "notes.txt").read_bytes() == b"extra"
    assert not (out / (saving.PLANNER_FILE + ".tmp")).exists()
    again = saving.saved_planner_backbone(out, info, backbone_dir)  # the family named in geovla_backbone.json
    assert type(again) is TinyBackbone and again.family == FAMILY and again is not backbone
    for k, v in backbone.state_dict().items():
        assert torch.equal(again.state_dict()[k], v), k
    fresh = TinyDecoder(info["feature_dim"], **info["decoder"])
    saving.load_decoder_state(fresh, state, str(out / saving.WEIGHTS_FILE))
    x = torch.randn(4, 8)
    torch.testing.assert_close(fresh.net(x), decoder.net(x), rtol=0, atol=0)
    override = TinyBackbone(8)
    assert saving.saved_planner_backbone(out, info, backbone_dir, override) is override


def test_the_names_are_exported_lazily_from_geovla_core():
    assert geovla_core.save_planner is saving.save_planner and geovla_core.read_planner is saving.read_planner
    assert geovla_core.resolve_backbone is backbones.resolve_backbone
    assert geovla_core.load_decoder_state is saving.load_decoder_state
    assert geovla_core.saved_planner_backbone is saving.saved_planner_backbone
    code = "import sys, geovla_core; print('torch' in sys.modules, 'geovla_core.saving' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


def test_a_missing_or_garbled_planner_json_is_a_clear_error(saved):
    out, _, _ = saved
    marker = out / saving.PLANNER_FILE
    good = marker.read_text()
    marker.unlink()
    with pytest.raises(ConfigError, match=r"not a saved geovla planner \(no geovla_planner.json\)"):
        saving.read_planner(out, "toy")
    marker.write_text('{"planner": "toy",\n "format_version": 1,,}')
    with pytest.raises(ConfigError, match=r"geovla_planner.json: invalid JSON at line 2"):
        saving.read_planner(out, "toy")
    marker.write_text("[1, 2]")
    with pytest.raises(ConfigError, match="geovla_planner.json: expected a JSON object"):
        saving.read_planner(out, "toy")
    marker.write_text(good)
    with pytest.raises(ConfigError, match="field 'planner' is 'toy', this loader reads 'other'"):
        saving.read_planner(out, "other")
    marker.write_text(json.dumps({**json.loads(good), "format_version": 7}))
    with pytest.raises(ConfigError, match="unsupported format_version 7"):
        saving.read_planner(out, "toy")
    info = json.loads(good)
    del info["feature_dim"]
    marker.write_text(json.dumps(info))
    with pytest.raises(ConfigError, match="field 'feature_dim' is missing"):
        saving.read_planner(out, "toy")


def test_weights_are_read_with_safetensors_only(saved, monkeypatch):
    out, _, decoder = saved
    with safe_open(str(out / saving.WEIGHTS_FILE), "pt") as f:  # a real safetensors file
        assert set(f.keys()) == set(decoder.state_dict())

    def no_pickle(*args, **kwargs):
        raise AssertionError("torch.load must not be used")

    monkeypatch.setattr(torch, "load", no_pickle)
    monkeypatch.setattr(pickle, "load", no_pickle)
    _, state, _ = saving.read_planner(out, "toy")
    assert set(state) == set(decoder.state_dict())
    # a pickled state dict under the weights' name is refused, not unpickled
    (out / saving.WEIGHTS_FILE).write_bytes(pickle.dumps(decoder.state_dict()))
    with pytest.raises(ConfigError, match="decoder.safetensors: cannot read decoder weights"):
        saving.read_planner(out, "toy")
    (out / saving.WEIGHTS_FILE).unlink()
    with pytest.raises(ConfigError, match="decoder.safetensors: cannot read decoder weights"):
        saving.read_planner(out, "toy")


def test_mismatched_weights_and_backbones_are_refused(saved, family):
    out, _, _ = saved
    info, state, backbone_dir = saving.read_planner(out, "toy")
    with pytest.raises(ValidationError, match=r"decoder.safetensors: decoder weights do not match"):
        saving.load_decoder_state(nn.Linear(8, 24), state, str(out / saving.WEIGHTS_FILE))
    with pytest.raises(ConfigError, match="decoder expects backbone hidden size 8, the backbone has 9"):
        saving.saved_planner_backbone(out, info, backbone_dir, TinyBackbone(9))
    with pytest.raises(ConfigError, match="backbone was not saved with the planner"):
        saving.saved_planner_backbone(out, info, None)


def test_resolve_backbone_errors(tmp_path, family):
    with pytest.raises(ConfigError, match="planner config needs 'backbone'"):
        backbones.resolve_backbone(None)
    with pytest.raises(ConfigError, match="'backbone' object int is not a geovla Backbone"):
        backbones.resolve_backbone(3)
    with pytest.raises(ConfigError, match="does-not-exist does not exist"):
        backbones.resolve_backbone(family, tmp_path / "does-not-exist")
    built = backbones.resolve_backbone(family, options={"hidden_size": 4})
    assert isinstance(built, TinyBackbone) and built.hidden_size == 4
    (tmp_path / backbones.BACKBONE_FILE).write_text('{"hidden_size": 4}')
    with pytest.raises(ConfigError, match="geovla_backbone.json: field 'family'"):
        backbones.resolve_backbone(str(tmp_path))
    (tmp_path / backbones.BACKBONE_FILE).write_text("{not json")
    with pytest.raises(ConfigError, match="geovla_backbone.json: cannot read the backbone marker"):
        backbones.resolve_backbone(str(tmp_path))
