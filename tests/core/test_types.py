import math

import numpy as np
import pytest

from geovla_core import Command, EgoState, PlanningInput, Trajectory, TrajectoryError, ValidationError, stack_inputs


def test_trajectory_defaults_are_navsim():
    t = Trajectory(np.zeros((8, 3)))
    assert t.num_poses == 8 and t.interval_s == 0.5 and math.isclose(t.horizon_s, 4.0)
    assert t.with_anchor().shape == (9, 3)


@pytest.mark.parametrize(
    "poses, message",
    [
        (np.zeros((8, 2)), "shape"),
        (np.zeros(8), "shape"),
        ([[0, 0, float("nan")]] * 8, "non-finite value nan at pose 0, field h"),
        ([[0, float("inf"), 0]] * 8, "field y"),
        (np.zeros((0, 3)), "at least one"),
        ([["a", 0, 0]], "not numeric"),
    ],
)
def test_trajectory_rejects_bad_poses(poses, message):
    with pytest.raises(TrajectoryError, match=message):
        Trajectory(poses)


@pytest.mark.parametrize("interval", [0, -0.5, float("nan"), "x"])
def test_trajectory_rejects_bad_interval(interval):
    with pytest.raises(TrajectoryError, match="interval_s"):
        Trajectory(np.zeros((8, 3)), interval_s=interval)


def test_trajectory_json_round_trip():
    poses = np.cumsum(np.full((8, 3), 0.25), axis=0)
    t = Trajectory(poses, interval_s=0.5)
    back = Trajectory.from_dict(t.to_dict())
    np.testing.assert_allclose(back.poses, poses)
    with pytest.raises(TrajectoryError, match="scene abc"):
        Trajectory.from_dict({"poses": [[0, 0]]}, where="scene abc")


def test_command_parse():
    assert Command.parse("left") is Command.LEFT
    assert Command.parse("TURN RIGHT") is Command.RIGHT
    assert Command.parse(1) is Command.STRAIGHT
    assert Command.UNKNOWN.one_hot().tolist() == [0, 0, 0, 1]
    with pytest.raises(ValidationError, match="known: left"):
        Command.parse("backwards")
    with pytest.raises(ValidationError):
        Command.parse(7)


def test_ego_state_validation():
    assert EgoState((3.0, 4.0)).speed == 5.0
    with pytest.raises(ValidationError, match="velocity"):
        EgoState((float("nan"), 0.0))


def test_planning_input_validation_and_batching():
    img = np.zeros((16, 32, 3), np.uint8)
    x = PlanningInput(img, np.zeros((4, 3)), EgoState((5.0, 0.0)), "straight")
    assert x.command is Command.STRAIGHT
    batch = stack_inputs([x, x])
    assert batch["images"].shape == (2, 16, 32, 3) and batch["ego_state"].shape == (2, 4)
    with pytest.raises(ValidationError, match="uint8"):
        PlanningInput(img.astype(float), np.zeros((4, 3)), EgoState(), Command.LEFT)
    with pytest.raises(ValidationError, match="history"):
        PlanningInput(img, np.zeros((4, 2)), EgoState(), Command.LEFT)
