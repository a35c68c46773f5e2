"""Generated scenes and front images stay what the straightforward implementation made.

``tests/data/scenes-reference`` holds 15 scenes (3 maps x indices 0-4, seed 0, drawn as
``geovla scenes build`` draws them) and their images, written by ``geovla_core/scenes`` at commit 2cee510,
before the batched simulation and the vectorised renderer. The optimised code must reproduce them:
numbers to 1e-9 (on the machine that wrote them they are bit-identical; the margin is for other CPUs'
libm), images with at most 0.1 % of pixels different (again bit-identical here). A deliberate change to
what scenes contain regenerates the reference and says why in its commit.
"""

from __future__ import annotations

import json
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from geovla_core.scenes.build import _generated, render_scene
from geovla_core.scenes.camera import Camera
from geovla_core.scenes.generated import GeneratorConfig, generate_scene
from geovla_core.scenes.render import render_front
from geovla_core.scenes.scene import MapRef

from .conftest import map_path

REF = Path(__file__).resolve().parents[1] / "data" / "scenes-reference"
RECORDS = json.loads((REF / "generated.json").read_text())["scenes"]
MAPS = sorted({r["map"] for r in RECORDS})
ATOL = 1e-9
MAX_PIXEL_FRACTION = 0.001


def _check(sc, r):
    assert sc.meta["maneuver"] == r["maneuver"]
    assert sc.command.name == r["command"] and sc.scenario == r["scenario"]
    assert list(sc.agents.ids) == r["agent_ids"] and list(sc.route.lane_ids) == r["route_lanes"]
    for got, want in ((sc.ego_pose, r["ego_pose"]), (sc.history, r["history"]), (sc.expert.poses, r["expert"]),
                      (np.array([sc.ego_state.velocity, sc.ego_state.acceleration]), r["ego_state"]),
                      (sc.agents.poses[::10], r["agent_poses_every_10"])):
        np.testing.assert_allclose(np.asarray(got, dtype=float), np.asarray(want, dtype=float), rtol=0, atol=ATOL)


def _differing(a: np.ndarray, b: np.ndarray) -> float:
    d = a != b
    return float((d.any(axis=-1) if d.ndim == 3 else d).mean())


@pytest.fixture(scope="module")
def built(load):
    """The reference indices of each map, generated as the builder does (batched, round by round)."""
    out = {}
    for rel in MAPS:
        rmap = load(rel)
        ref = MapRef.for_file(map_path(rel), rmap.name)
        idx = sorted(r["index"] for r in RECORDS if r["map"] == rel)
        out[rel] = (rmap, dict(zip(idx, _generated(rmap, ref, "t", 0, idx, GeneratorConfig(), ""))))
    return out


@pytest.mark.parametrize("r", RECORDS, ids=lambda r: f"{Path(r['map']).stem}-{r['index']}")
def test_scene_and_image_as_reference(built, r):
    rmap, scenes = built[r["map"]]
    sc = scenes[r["index"]]
    _check(sc, r)
    cam = Camera()
    img = render_scene(sc, rmap, cam).image
    want = np.asarray(Image.open(REF / r["image"]).convert("RGB"))
    assert _differing(img, want) <= MAX_PIXEL_FRACTION
    _, labels = render_front(rmap, sc.ego_pose, None, cam, return_labels=True)
    assert _differing(labels, np.asarray(Image.open(REF / r["labels_no_agents"]))) <= MAX_PIXEL_FRACTION


def test_one_draw_at_a_time_equals_the_batch(load):
    """generate_scene (one simulation per draw) gives the scenes of the batched builder."""
    for r in [r for r in RECORDS if r["map"] == MAPS[0]][:3]:
        rmap = load(r["map"])
        ref = MapRef.for_file(map_path(r["map"]), rmap.name)
        key = zlib.crc32(rmap.name.encode())
        rng = np.random.default_rng(np.random.SeedSequence([0, key, r["index"], r["attempt"]]))
        _check(generate_scene(rmap, ref, "one", rng), r)


def test_simulate_many_equals_one_group_at_a_time(load):
    """Vehicles of different groups never interact: each group's rollout is its own simulation's, bit for bit
    (also a group of the ego alone, which has no pairs to search)."""
    from geovla_core.scenes import generated as gen
    from geovla_core.scenes.idm import simulate, simulate_many

    rmap = load(MAPS[0])
    groups = []
    for j in range(6):
        d = gen.draw_scene(rmap, np.random.default_rng(j), GeneratorConfig(), None)
        if d is not None:
            groups.append([d.ego] + [a for a, _ in d.agents])
    groups.append(groups[0][:1])
    assert len(groups) >= 4
    together = simulate_many(groups, 60, 0.1)
    for g, roll in zip(groups, together):
        alone = simulate(g, 60, 0.1)
        for a in ("s", "v", "a"):
            np.testing.assert_array_equal(getattr(roll, a), getattr(alone, a))


def _slab_reference(rays, origin, center, heading, size):
    """The per-box slab test as first written (before the pairs were vectorised)."""
    c, s = np.cos(heading), np.sin(heading)
    rel = origin[:2] - center
    o = np.array([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1], origin[2]])
    d = np.column_stack([rays[:, 0] * c + rays[:, 1] * s, -rays[:, 0] * s + rays[:, 1] * c, rays[:, 2]])
    lo = np.array([-size[0] / 2, -size[1] / 2, 0.0])
    hi = np.array([size[0] / 2, size[1] / 2, size[2]])
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - o) / d, (hi - o) / d
    t1, t2 = np.where(np.isnan(t1), -np.inf, t1), np.where(np.isnan(t2), np.inf, t2)
    tmin, tmax = np.minimum(t1, t2), np.maximum(t1, t2)
    t_near, t_far = tmin.max(axis=1), tmax.min(axis=1)
    hit = (t_near <= t_far) & (t_near > 1e-6)
    return np.where(hit, t_near, np.inf), np.argmax(tmin, axis=1)


def test_box_zbuffer_equals_every_ray_against_every_box():
    """_ray_boxes (rays limited to each box's rectangle or heading wedge, all pairs at once) against the
    plain loop over boxes with every ray, on random boxes around the ego (many straddle the image plane)."""
    from geovla_core.scenes.render import Boxes, _ray_boxes

    cam = Camera()
    rays, origin = cam.ground_grid.rays, cam.position
    rng = np.random.default_rng(3)
    for _ in range(25):
        m = int(rng.integers(1, 8))
        boxes = Boxes.from_agents(rng.uniform([-8, -8], [25, 8], (m, 2)), rng.uniform(-np.pi, np.pi, m),
                                  rng.uniform(0.5, 12, m), rng.uniform(0.5, 3, m), rng.choice(["car", "bus"], m))
        t_best, k_best, f_best = np.full(len(rays), np.inf), np.full(len(rays), -1), np.zeros(len(rays), int)
        for k in range(m):
            t, f = _slab_reference(rays, origin, boxes.centers[k], boxes.headings[k], boxes.sizes[k])
            closer = t < t_best
            t_best[closer], k_best[closer], f_best[closer] = t[closer], k, f[closer]
        seen = k_best >= 0
        t, k, f = _ray_boxes(cam, boxes)
        np.testing.assert_array_equal(t, t_best)
        np.testing.assert_array_equal(k, k_best)
        np.testing.assert_array_equal(f[seen], f_best[seen])
