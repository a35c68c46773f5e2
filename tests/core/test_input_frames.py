"""Planners reading earlier front frames (``input_frames``, DynVLA's t - 1 s): the typed ``PlanningInput`` fields,
the backbone encoding of several frames, the scene dataset rendering them from the scenes' past agents, the
feature cache storing both frames' tokens, and no extra work at all for a planner that reads the current image."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from geovla_core import (CURRENT_FRAME, EgoState, PlanningInput, ValidationError, VLAPlanner, check_input_frames,
                         encode_frames, encode_inputs, input_frames, stack_inputs)
from geovla_core.planner import BackboneOutput
from geovla_core.recipe.feature_cache import FRAME_IDS, FeatureCache, build_feature_cache
from geovla_core.recipe.plan_samples import planner_dataset
from geovla_core.testing import TinyBackbone

IMG = np.zeros((32, 32, 3), np.uint8)
HIST = np.zeros((4, 3))


def _input(image=IMG, **kw) -> PlanningInput:
    return PlanningInput(image, HIST, EgoState((3.0, 0.0)), "straight", **kw)


# ------------------------------------------------------------------ the typed fields
def test_past_images_are_validated_in_one_line_naming_the_field():
    past = np.full_like(IMG, 9)
    x = _input(past_images=(past,), past_times_s=(-1,))
    assert x.past_times_s == (-1.0,) and x.frame_images((-1.0, 0.0))[0] is x.past_images[0]
    assert x.frame_images()[0] is x.image
    cases = [(dict(past_images=(np.zeros((32, 16, 3), np.uint8),), past_times_s=(-1.0,)), r"past_images\[0\] has shape"),
             (dict(past_images=(past.astype(np.float32),), past_times_s=(-1.0,)), r"past_images\[0\] must be \(H, W, 3\) uint8"),
             (dict(past_images=(past,), past_times_s=()), "1 past_images"),
             (dict(past_images=(past,), past_times_s=(0.5,)), r"past_times_s\[0\] must be a distinct negative"),
             (dict(past_images=(past, past), past_times_s=(-1.0, -1.0)), r"past_times_s\[0\]"),
             (dict(past_images=(past,), past_times_s=("x",)), "past_times_s must be numbers")]
    for kw, match in cases:
        with pytest.raises(ValidationError, match=match) as err:
            _input(**kw)
        assert "\n" not in str(err.value)
    with pytest.raises(ValidationError, match=r"field 'past_images' has no image at -1 s \(has: none\)"):
        _input(token="tok").frame_images((-1.0, 0.0))


def test_input_frames_are_checked():
    assert check_input_frames([-1, 0]) == (-1.0, 0.0)
    for bad in ((), (0.0, -1.0), (-1.0,), (-1.0, -1.0, 0.0), (float("nan"), 0.0), 3):
        with pytest.raises(ValidationError, match="input_frames"):
            check_input_frames(bad, "p")
    assert input_frames(object()) == CURRENT_FRAME


def test_stack_inputs_adds_frames_only_when_asked():
    x = _input(image=np.full_like(IMG, 2), past_images=(np.full_like(IMG, 1),), past_times_s=(-1.0,))
    assert "frames" not in stack_inputs([x, x])
    b = stack_inputs([x, x], (-1.0, 0.0))
    assert b["frames"].shape == (2, 2, 32, 32, 3) and (b["frames"][:, 0] == 1).all() and (b["frames"][:, 1] == 2).all()


# ------------------------------------------------------------------ encoding several frames
def test_encode_frames_concatenates_both_frames_tokens_with_their_frame_ids():
    torch.manual_seed(0)
    bb = TinyBackbone().eval()
    frames = torch.rand(3, 2, 3, 32, 32)
    prompts = ["go", "go straight now", "a"]  # uneven prompt lengths: padding inside each frame's sequence
    with torch.no_grad():
        out = encode_frames(bb, frames, prompts)
        parts = [bb.encode(frames[:, k], prompts) for k in range(2)]
    n = [p.attention_mask.sum(1) for p in parts]
    assert torch.equal(out.attention_mask.sum(1), n[0] + n[1])
    assert out.hidden_states.shape[:2] == out.frame_ids.shape == out.attention_mask.shape
    for i in range(3):  # valid tokens first: frame 0's valid tokens, then frame 1's, then padding
        k0, k1 = int(n[0][i]), int(n[1][i])
        assert out.attention_mask[i, : k0 + k1].all() and not out.attention_mask[i, k0 + k1:].any()
        assert (out.frame_ids[i, :k0] == 0).all() and (out.frame_ids[i, k0:k0 + k1] == 1).all()
        torch.testing.assert_close(out.hidden_states[i, :k0], parts[0].hidden_states[i][parts[0].attention_mask[i].bool()])
        torch.testing.assert_close(out.hidden_states[i, k0:k0 + k1],
                                   parts[1].hidden_states[i][parts[1].attention_mask[i].bool()])
    one = encode_frames(bb, frames[:, 1:], prompts)  # one frame: the backbone's own encode, no frame ids
    assert one.frame_ids is None and torch.equal(one.hidden_states, parts[1].hidden_states)
    with pytest.raises(ValidationError, match=r"\(B, T, 3, H, W\)"):
        encode_frames(bb, frames[:, 0], prompts)


def test_a_multi_frame_backbone_encodes_the_frames_itself():
    class OneSequence(TinyBackbone):
        def encode_frames(self, images, prompts):
            out = self.encode(images.flatten(1, 2)[:, -3:], prompts)  # stand-in: any one-sequence encoding
            ids = torch.zeros_like(out.attention_mask)
            ids[:, 8:] = 1
            return replace(out, frame_ids=ids)

    bb = OneSequence()
    out = encode_frames(bb, torch.rand(2, 2, 3, 32, 32), ["a", "b"])
    assert out.frame_ids[:, 8:].eq(1).all()


class _Recorder(TinyBackbone):
    def __init__(self):
        super().__init__()
        self.calls = []

    def encode(self, images, prompts):
        self.calls.append(images.clone())
        return super().encode(images, prompts)


class _Decoder(torch.nn.Module):
    num_poses, interval_s = 8, 0.5

    def __init__(self):
        super().__init__()
        self.w = torch.nn.Linear(32, 24)
        self.seen = None

    def predict(self, features, history, ego_state, command):
        self.seen = features
        return self.w(features.mean_pool()).view(-1, 8, 3)

    def loss(self, *a):
        raise NotImplementedError


def test_a_planner_reading_the_current_image_never_gets_or_encodes_an_earlier_frame(monkeypatch):
    from geovla_core.scenes import input_frames as frames_mod

    bb = _Recorder()
    planner = VLAPlanner(bb, _Decoder())
    past = np.full_like(IMG, 200)
    x = _input(image=np.full_like(IMG, 10), past_images=(past,), past_times_s=(-1.0,))
    planner.plan(x)
    assert len(bb.calls) == 1 and bb.calls[0].shape == (1, 3, 32, 32)
    assert torch.allclose(bb.calls[0], torch.full_like(bb.calls[0], 10 / 255))  # the current image only
    assert planner.decoder.seen.frame_ids is None
    # the data pipeline hands such a planner the dataset untouched: nothing is rendered
    monkeypatch.setattr(frames_mod, "render_front_at", lambda *a, **k: pytest.fail("rendered an earlier frame"))
    data = object()
    assert planner_dataset(data, planner) is data

    class TwoFrames(VLAPlanner):
        input_frames = (-1.0, 0.0)

    bb2 = _Recorder()
    two = TwoFrames(bb2, _Decoder())
    two.plan(x)
    assert [c.shape[0] for c in bb2.calls] == [1, 1]
    assert torch.allclose(bb2.calls[0], torch.full_like(bb2.calls[0], 200 / 255))  # t - 1 s first
    assert two.decoder.seen.frame_ids is not None and set(two.decoder.seen.frame_ids.unique().tolist()) == {0, 1}
    with pytest.raises(ValidationError, match="field 'past_images' has no image at -1 s"):
        two.plan(_input())


# ------------------------------------------------------------------ the scene dataset renders the earlier frame
@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    from geovla_core.testing import scene_dataset

    return scene_dataset(tmp_path_factory.mktemp("frames_scenes"), n=6, seed=1)


def test_the_earlier_frame_is_rendered_from_the_past_agents_and_history(scenes):
    from geovla_core.scenes.camera import Camera
    from geovla_core.scenes.frames import world_to_ego_poses
    from geovla_core.scenes.render import Boxes, render_front

    assert scenes[0].input.past_images == ()  # the plain dataset: the current image only
    view = scenes.with_input_frames((-1.0, 0.0))
    assert view is not scenes and scenes.input_frames == CURRENT_FRAME and scenes.with_input_frames([0]) is scenes
    moved = 0
    for i in range(len(scenes)):
        sample = view[i]
        scene = sample.scene
        x = sample.input
        assert x.past_times_s == (-1.0,) and x.past_images[0].shape == x.image.shape == (32, 64, 3)
        np.testing.assert_array_equal(x.image, scenes[i].input.image)
        ego, tracks = scene.history_world()[1], scene.past_agents  # history pose 1 of 4 is t - 1 s
        ok = tracks.valid[2]
        local = world_to_ego_poses(tracks.poses[2, ok], ego).reshape(-1, 3)
        boxes = Boxes.from_agents(local[:, :2], local[:, 2], tracks.sizes[ok, 0], tracks.sizes[ok, 1],
                                  [t for t, v in zip(tracks.types, ok) if v]) if ok.any() else None
        want = render_front(scene.load_map(), ego, boxes, Camera(scenes.camera))
        np.testing.assert_array_equal(x.past_images[0], want)
        moved += not np.array_equal(x.past_images[0], x.image)
    assert moved >= len(scenes) - 1  # the ego and the agents moved in the last second


def test_scenes_without_past_agents_are_a_one_line_error(scenes):
    from geovla_core.scenes.input_frames import with_input_frames

    old = replace(scenes.scene(0), past_agents=None)
    with pytest.raises(ValidationError, match=r"planner 'x' reads the front image at -1 s, rendered from the scene's "
                                              r"past agents .*no past agent states") as err:
        with_input_frames(old.planning_input(), old, (-1.0, 0.0), scenes.camera, "planner 'x'")
    assert "\n" not in str(err.value)


# ------------------------------------------------------------------ the feature cache keeps both frames
def test_feature_cache_stores_the_frame_of_every_token(tmp_path):
    torch.manual_seed(0)
    bb = TinyBackbone().eval()
    inputs = [_input(image=(np.random.default_rng(i).random((32, 32, 3)) * 255).astype(np.uint8),
                     past_images=(np.full_like(IMG, i),), past_times_s=(-1.0,)) for i in range(5)]
    prompts = ["a b c", "d", "e f", "g", "h i j k"]
    with torch.no_grad():
        feats = [encode_inputs(bb, inputs[i:i + 2], prompts[i:i + 2], (-1.0, 0.0)) for i in (0, 2, 4)]
    spans = [list(range(i, min(5, i + 2))) for i in (0, 2, 4)]
    cache = build_feature_cache(tmp_path / "c", zip(spans, feats), 5, 32, "k", dtype="int8", int8_scales="channel")
    assert (tmp_path / "c" / FRAME_IDS) in cache.files
    got = FeatureCache(tmp_path / "c").get([0, 1, 2, 3, 4])
    for span, f in zip(spans, feats):
        for row, i in enumerate(span):
            n = int(f.attention_mask[row].sum())
            assert torch.equal(got.frame_ids[i, :n], f.frame_ids[row, :n])
            step = f.hidden_states[row, :n].abs().amax() / 127
            assert (got.hidden_states[i, :n] - f.hidden_states[row, :n]).abs().max() <= step
    one = build_feature_cache(tmp_path / "d", [([0], BackboneOutput(torch.ones(1, 3, 32), torch.ones(1, 3)))], 1, 32, "k")
    assert one.frame_ids is None and not (tmp_path / "d" / FRAME_IDS).exists()
    assert one.get([0]).frame_ids is None


def test_plan_input_json_reads_the_earlier_frames(tmp_path):
    import json

    from PIL import Image

    from geovla_core.cli.plan import read_input

    Image.fromarray(np.full((8, 16, 3), 5, np.uint8)).save(tmp_path / "now.png")
    Image.fromarray(np.full((8, 16, 3), 250, np.uint8)).save(tmp_path / "before.png")
    rec = {"image": "now.png", "history": HIST.tolist(), "ego_state": {"velocity": [1, 0]}, "command": "left",
           "past_images": [{"image": "before.png", "time_s": -1.0}]}
    (tmp_path / "in.json").write_text(json.dumps(rec))
    x = read_input(str(tmp_path / "in.json"))
    assert x.past_times_s == (-1.0,) and (x.past_images[0] == 250).all() and (x.image == 5).all()
    (tmp_path / "bad.json").write_text(json.dumps({**rec, "past_images": [{"image": "before.png"}]}))
    with pytest.raises(ValidationError, match="bad.json: field 'past_images' must be a list"):
        read_input(str(tmp_path / "bad.json"))
    (tmp_path / "gone.json").write_text(json.dumps({**rec, "past_images": [{"image": "no.png", "time_s": -1}]}))
    with pytest.raises(ValidationError, match=r"gone.json: field 'past_images\[0\].image'"):
        read_input(str(tmp_path / "gone.json"))
