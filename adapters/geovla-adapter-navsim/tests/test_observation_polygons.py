"""The scoring scene rebuilds exactly the object polygons NAVSIM stored in each cache's 51 occupancy maps."""

from __future__ import annotations

import dataclasses
import json
import pickle
from pathlib import Path

import numpy as np
import pytest
import shapely

from geovla_adapter_navsim.metric_cache import iter_metric_cache
from geovla_core.scoring import scene_from_dict
from geovla_core.scoring.observation import Observation

DATA = Path(__file__).resolve().parent / "data"
CACHES = [DATA / "navsim-metric-cache" / "metric_cache", DATA / "real-caches" / "navsim-raw" / "metric_cache",
          DATA / "real-caches" / "navsim-raw-b" / "metric_cache"]


def _rebuilt_vs_stored(cache) -> float:
    scene = cache.to_scoring_scene()
    obs = Observation.from_tracks(scene.tracks)
    index = {t: i for i, t in enumerate(obs.tokens)}
    worst = 0.0
    n = 0
    for frame, (tokens, polys) in enumerate(zip(cache.observation_tokens, cache.observation_polygons)):
        for token, stored in zip(tokens, polys):
            e = obs.frame_entries[index[token], frame]
            assert e >= 0, (cache.token, token, frame)
            ours = shapely.get_coordinates(obs.entry_polygons[e])
            worst = max(worst, float(np.abs(ours - shapely.get_coordinates(stored)).max()))
            n += 1
    assert n == int((obs.frame_entries >= 0).sum())  # nothing extra either
    return worst


@pytest.mark.parametrize("root", CACHES, ids=lambda p: p.parent.name)
def test_every_stored_polygon_is_rebuilt(root: Path):
    assert max(_rebuilt_vs_stored(c) for c in iter_metric_cache(root)) < 1e-9


def test_boxes_that_change_size_keep_their_size_per_frame():
    cache = next(c for c in iter_metric_cache(CACHES[2]) if c.objects)
    token = next(iter(cache.objects))
    frame = next(i for i, ts in enumerate(cache.observation_tokens) if token in ts and i > 0)
    polys = [p.copy() for p in cache.observation_polygons]
    j = cache.observation_tokens[frame].index(token)
    polys[frame][j] = shapely.affinity.scale(polys[frame][j], 1.2, 1.2)  # an interpolated, larger box
    grown = dataclasses.replace(cache, observation_polygons=tuple(polys))
    track = next(t for t in grown.to_scoring_scene().tracks if t.token == token)
    assert track.sizes is not None and track.sizes[frame, 0] > track.length
    assert _rebuilt_vs_stored(grown) < 1e-9
    # the scene's JSON form keeps the per-frame sizes
    scene = grown.to_scoring_scene()
    again = scene_from_dict(json.loads(json.dumps(scene.to_dict())))
    back = next(t for t in again.tracks if t.token == token)
    np.testing.assert_array_equal(back.sizes, track.sizes)
    # and so does its pickled form, as load_metric_cache(workers > 1) and the scorer's workers send it
    again = pickle.loads(pickle.dumps(scene))  # noqa: S301 - our own object
    np.testing.assert_array_equal(next(t for t in again.tracks if t.token == token).sizes, track.sizes)
    unchanged = next(t for t in cache.to_scoring_scene().tracks if t.token == token)
    assert unchanged.sizes is None
