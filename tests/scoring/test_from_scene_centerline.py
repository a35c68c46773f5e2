"""The route centreline's headings in the scene -> scoring conversion: nuPlan's per-lane ``discrete_path``
headings, also where the route repeats the vertex two lanes share (a zero-length step)."""

from __future__ import annotations

import numpy as np

from geovla_core.scoring.from_scene import _centerline


def test_headings_point_to_the_next_vertex_and_the_last_repeats():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    np.testing.assert_allclose(_centerline(xy)[:, 2], [0.0, np.pi / 2, np.pi, np.pi])


def test_a_repeated_joint_vertex_keeps_the_heading_of_the_lane_it_ends():
    # a westbound lane (heading pi) ends at (-2, 0), a connector starting at that same vertex turns south
    xy = np.array([[0.0, 0.0], [-1.0, 0.0], [-2.0, 0.0], [-2.0, 0.0], [-3.0, -1.0], [-3.0, -2.0]])
    h = _centerline(xy)[:, 2]
    # as the concatenated discrete paths of the two lanes: the lane's last vertex repeats its last step's
    # heading (pi), the connector's first vertex points along the connector; arctan2(0, 0) = 0 was wrong
    np.testing.assert_allclose(h, [np.pi, np.pi, np.pi, np.arctan2(-1, -1), -np.pi / 2, -np.pi / 2])
    np.testing.assert_allclose(_centerline(xy)[:, :2], xy)


def test_repeats_at_the_start_take_the_first_real_step():
    xy = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 1.0], [0.0, 2.0]])
    np.testing.assert_allclose(_centerline(xy)[:, 2], [np.pi / 2] * 4)
