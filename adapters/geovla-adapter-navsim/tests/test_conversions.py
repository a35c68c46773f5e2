"""AgentInput -> PlanningInput, poses and frames, command one-hot: NAVSIM's side without navsim
(``geovla_adapter_navsim.testing`` mirrors NAVSIM v1.1's AgentInput)."""

from __future__ import annotations

import numpy as np
import pytest

from geovla_adapter_navsim.conversions import (
    CAMERAS,
    absolute_poses,
    agent_input_to_planning_input,
    command_from_one_hot,
    command_one_hot,
    relative_poses,
    resample_trajectory,
    sensor_config_fields,
)
from geovla_adapter_navsim.testing import WORLD, AgentInput, fake_agent_input
from geovla_core import Command, Trajectory, ValidationError




def test_relative_and_absolute_poses_invert_each_other_and_match_by_hand():
    local = relative_poses(WORLD[-1], WORLD)
    np.testing.assert_allclose(local[-1], [0.0, 0.0, 0.0], atol=1e-9)
    # by hand: rotate the offset by minus the current heading; the first pose is 13 m behind
    dx, dy = WORLD[0, :2] - WORLD[-1, :2]
    c, s = np.cos(0.85), np.sin(0.85)
    assert local[0, 0] == pytest.approx(c * dx + s * dy) and local[0, 0] == pytest.approx(-13.1704, abs=1e-4)
    assert local[0, 1] == pytest.approx(-s * dx + c * dy)
    assert local[0, 2] == pytest.approx(0.70 - 0.85)
    np.testing.assert_allclose(absolute_poses(WORLD[-1], local), WORLD, atol=1e-6)
    # headings wrap into [-pi, pi)
    wrapped = relative_poses([0.0, 0.0, 3.1], np.array([[1.0, 0.0, -3.1]]))
    assert wrapped[0, 2] == pytest.approx(2 * np.pi - 6.2)


@pytest.mark.parametrize("index, command", [(0, Command.LEFT), (1, Command.STRAIGHT), (2, Command.RIGHT),
                                            (3, Command.UNKNOWN)])
def test_command_one_hot_round_trip(index: int, command: Command):
    v = np.zeros(4, dtype=np.int64)
    v[index] = 1
    assert command_from_one_hot(v) is command
    assert command_one_hot(command).tolist() == v.tolist()


def test_bad_commands():
    assert command_from_one_hot([0, 0, 0, 0]) is Command.UNKNOWN
    with pytest.raises(ValidationError, match="exactly one entry"):
        command_from_one_hot([1, 1, 0, 0])
    with pytest.raises(ValidationError, match="one-hot vector of 4"):
        command_from_one_hot([1, 0, 0])


@pytest.mark.parametrize("in_global_frame", [False, True])
def test_agent_input_to_planning_input(in_global_frame: bool):
    img = np.arange(8 * 16 * 3, dtype=np.uint8).reshape(8, 16, 3)
    x = agent_input_to_planning_input(fake_agent_input(WORLD, command=0, image=img, in_global_frame=in_global_frame),
                                      token="tok")
    assert x.token == "tok" and x.command is Command.LEFT
    assert np.array_equal(x.image, img)
    np.testing.assert_allclose(x.history, relative_poses(WORLD[-1], WORLD), atol=2e-5)  # float32 in AgentInput
    np.testing.assert_allclose(x.history[-1], 0.0, atol=1e-6)
    assert x.ego_state.velocity == (8.0, 0.25) and x.ego_state.acceleration == (0.5, -0.125)  # the current frame's


def test_agent_input_errors_name_the_field():
    ai = fake_agent_input(WORLD)
    ai.cameras[-1].cam_f0.image = None
    with pytest.raises(ValidationError, match=r"cameras\[3\]\.cam_f0\.image is empty: .*get_sensor_config"):
        agent_input_to_planning_input(ai)
    ai = fake_agent_input(WORLD)
    ai.ego_statuses[1].ego_pose = np.zeros(2)
    with pytest.raises(ValidationError, match=r"ego_statuses\[1\]\.ego_pose"):
        agent_input_to_planning_input(ai)
    with pytest.raises(ValidationError, match="ego_statuses is empty"):
        agent_input_to_planning_input(AgentInput([], [], []))


def test_float_images_become_uint8():
    x = agent_input_to_planning_input(fake_agent_input(WORLD, image=np.full((4, 4, 3), 0.5)))
    assert x.image.dtype == np.uint8 and int(x.image[0, 0, 0]) == 128


def test_resample_trajectory():
    poses = np.stack([np.arange(1, 11) * 0.4 * 5.0, np.zeros(10), np.zeros(10)], axis=1)  # 10 poses at 0.4 s, 5 m/s
    out = resample_trajectory(Trajectory(poses, interval_s=0.4), 8, 0.5)
    np.testing.assert_allclose(out[:, 0], np.arange(1, 9) * 0.5 * 5.0)
    same = Trajectory(poses[:8], interval_s=0.5)
    assert resample_trajectory(same, 8, 0.5) is not None and np.array_equal(resample_trajectory(same, 8, 0.5), poses[:8])
    with pytest.raises(ValidationError, match="covers 2 s"):
        resample_trajectory(Trajectory(poses[:4], interval_s=0.5), 8, 0.5)


def test_sensor_config_fields():
    f = sensor_config_fields()
    assert f["cam_f0"] == [3] and f["lidar_pc"] is False
    assert set(f) == set(CAMERAS) | {"lidar_pc"} and all(f[c] is False for c in CAMERAS if c != "cam_f0")
    assert sensor_config_fields([0, 3, 3])["cam_f0"] == [0, 3]
    with pytest.raises(ValidationError, match="unknown NAVSIM camera"):
        sensor_config_fields(camera="cam_x")


def test_earlier_camera_frames_for_a_planner_reading_them():
    from geovla_adapter_navsim.conversions import camera_frame_indices

    assert camera_frame_indices() == (3,) and camera_frame_indices((-1.0, 0.0)) == (1, 3)
    with pytest.raises(ValidationError, match="-0.7 s, which is not one of NAVSIM's 4 history frames"):
        camera_frame_indices((-0.7, 0.0))
    with pytest.raises(ValidationError, match="-2 s"):
        camera_frame_indices((-2.0, 0.0))
    now, before = np.full((8, 16, 3), 7, np.uint8), np.full((8, 16, 3), 200, np.uint8)
    ai = fake_agent_input(WORLD, image=now, earlier_images={1: before})
    x = agent_input_to_planning_input(ai, frames=(-1.0, 0.0))
    assert x.past_times_s == (-1.0,) and (x.past_images[0] == 200).all() and (x.image == 7).all()
    assert agent_input_to_planning_input(ai).past_images == ()  # a planner reading the current image only
    with pytest.raises(ValidationError, match=r"AgentInput.cameras\[1\].cam_f0.image is empty"):
        agent_input_to_planning_input(fake_agent_input(WORLD, image=now), frames=(-1.0, 0.0))
