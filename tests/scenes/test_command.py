import numpy as np
import pytest

from geovla_core.scenes.command import navsim_command
from geovla_core.types import Command


def _route(y_at_20: float) -> np.ndarray:
    x = np.linspace(-10, 60, 141)
    return np.column_stack([x, np.where(x > 0, y_at_20 * np.clip(x / 20.0, 0, None), 0.0)])


@pytest.mark.parametrize("y, want", [(2.0, Command.LEFT), (1.99, Command.STRAIGHT), (-1.99, Command.STRAIGHT),
                                     (-2.0, Command.RIGHT), (6.0, Command.LEFT), (0.0, Command.STRAIGHT)])
def test_thresholds_at_20m(y, want):
    # ego at the origin heading +x; the route's point 20 m (of arc length) ahead has lateral offset close to y
    route = _route(y)
    # arc length grows with the lateral offset, so place the sample exactly: straight line to (x, y) with |.|=20
    ang = np.arcsin(y / 20.0)
    route = np.array([[-10.0, 0.0], [0.0, 0.0], [20 * np.cos(ang), y], [20 * np.cos(ang) + 30, y]])
    assert navsim_command(route, np.array([0.0, 0.0, 0.0])) == want


def test_rule_uses_the_ego_frame_and_projection():
    route = np.array([[0.0, 0.0], [0.0, 100.0]])  # a road going north
    # ego heading north at (0, 10): the route ahead is straight
    assert navsim_command(route, np.array([0.0, 10.0, np.pi / 2])) == Command.STRAIGHT
    # ego heading east on the same road: the point 20 m ahead lies to its left
    assert navsim_command(route, np.array([0.0, 10.0, 0.0])) == Command.LEFT


def test_unknown_without_route():
    assert navsim_command(None, np.zeros(3)) == Command.UNKNOWN
