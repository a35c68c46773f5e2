"""The separating-axis test that spares GEOS most ego/object ``intersects`` calls agrees with GEOS."""

import numpy as np
import shapely

from geovla_core.scoring.ego_box import (
    SEPARATION_MARGIN,
    box_coords,
    closed_rings,
    ring_polygons,
    separating_axis_test,
)


def _boxes(rng, n, origin):
    centers = origin + rng.uniform(-4.0, 4.0, (n, 2))
    return box_coords(centers, rng.uniform(-np.pi, np.pi, n), rng.uniform(0.2, 3.0, n), rng.uniform(0.2, 1.5, n))


def _geos(a, b):
    return shapely.intersects(ring_polygons(closed_rings(a)), ring_polygons(closed_rings(b)))


def test_decided_pairs_match_geos_at_map_scale_coordinates():
    rng = np.random.default_rng(0)
    origin = np.array([664_000.0, 3_997_000.0])  # UTM-sized, as map coordinates are
    a, b = _boxes(rng, 20_000, origin), _boxes(rng, 20_000, origin)
    hit, decided = separating_axis_test(a[:, :4], b[:, :4])
    geos = _geos(a, b)
    assert decided.mean() > 0.99 and 0.1 < geos.mean() < 0.9  # both outcomes occur and are decided
    np.testing.assert_array_equal(hit[decided], geos[decided])


def test_touching_degenerate_and_non_finite_boxes_are_left_to_geos():
    a = box_coords(np.array([[0.0, 0.0]] * 4), np.zeros(4), np.full(4, 2.0), np.full(4, 1.0))
    touching = box_coords(np.array([[4.0, 0.0]]), np.zeros(1), 2.0, 1.0)  # shares the edge x = 2
    just_apart = box_coords(np.array([[4.0 + 10 * SEPARATION_MARGIN, 0.0]]), np.zeros(1), 2.0, 1.0)
    flat = box_coords(np.array([[0.5, 0.0]]), np.zeros(1), 1.0, 0.0)  # zero width: a segment
    nan = box_coords(np.array([[np.nan, 0.0]]), np.zeros(1), 1.0, 1.0)
    b = np.concatenate([touching, just_apart, flat, nan])
    hit, decided = separating_axis_test(a[:, :4], b[:, :4])
    assert decided.tolist() == [False, True, False, False]
    assert not hit[1]
    assert _geos(a[:1], touching)[0]  # GEOS, which decides the undecided ones, counts touching as a hit
