"""u_plan -> SONIC planner message: geometry of the VR targets, directions, modes and speeds."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.frames import make_transform, quat_wxyz_to_matrix, rot_z
from pipeline.planning.command import LocomotionMode, NavCommand, TaskSpaceCommand
from pipeline.sonic.mapping import MappingConfig, MappingError, mode_for_speed, task_command_to_planner
from pipeline.sonic.protocol import decode_planner, encode_planner


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


R_LEFT = rot_z(0.3) @ _rot_x(-0.4)
R_RIGHT = _rot_y(1.2) @ rot_z(-0.7)
R_HEAD = rot_z(0.15)
P_LEFT = np.array([0.15, 0.25, -0.20])
P_RIGHT = np.array([0.45, -0.35, 0.05])
P_HEAD = np.array([0.02, 0.0, 0.40])


def _command(*, mode=LocomotionMode.WALK, speed=1.2, movement=(0.0, 1.0, 0.0), facing=(1.0, 0.0, 0.0),
             height=0.74, compliance=(0.5, 0.2, 0.0)) -> TaskSpaceCommand:
    return TaskSpaceCommand(
        T_pelvis_head=make_transform(R_HEAD, P_HEAD),
        T_pelvis_left_wrist=make_transform(R_LEFT, P_LEFT),
        T_pelvis_right_wrist=make_transform(R_RIGHT, P_RIGHT),
        base_height_m=height,
        nav=NavCommand(movement_world=np.array(movement, float), facing_world=np.array(facing, float),
                       speed_mps=speed, mode=mode),
        compliance=compliance,
    )


def test_vr_targets_are_the_three_poses_in_sonic_order():
    msg = task_command_to_planner(_command())
    np.testing.assert_allclose(msg.vr_position, np.concatenate([P_LEFT, P_RIGHT, P_HEAD]), atol=1e-7)
    q = msg.vr_orientation.reshape(3, 4).astype(float)
    for qi, R in zip(q, (R_LEFT, R_RIGHT, R_HEAD)):
        assert abs(np.linalg.norm(qi) - 1.0) < 1e-6
        # The quaternion must rotate vectors exactly like the target rotation.
        np.testing.assert_allclose(quat_wxyz_to_matrix(qi), R, atol=1e-6)
    np.testing.assert_allclose(msg.vr_compliance, [0.5, 0.2, 0.0], atol=1e-7)


def test_walking_command_carries_mode_speed_height_and_directions():
    msg = task_command_to_planner(_command(movement=(0.0, 3.0, 0.0), facing=(2.0, 0.0, 0.5)))
    assert msg.mode == LocomotionMode.WALK
    assert msg.speed == pytest.approx(1.2, abs=1e-6)
    assert msg.height == pytest.approx(0.74, abs=1e-6)
    np.testing.assert_allclose(msg.movement, [0, 1, 0], atol=1e-7)  # unit
    np.testing.assert_allclose(msg.facing, [1, 0, 0], atol=1e-7)  # planar unit


def test_idle_sends_default_speed_and_movement_along_facing():
    msg = task_command_to_planner(_command(mode=LocomotionMode.IDLE, speed=0.0, movement=(0, 0, 0),
                                           facing=(0.0, -1.0, 0.0)))
    assert msg.mode == LocomotionMode.IDLE and msg.speed == -1.0
    np.testing.assert_allclose(msg.movement, [0, -1, 0], atol=1e-7)
    np.testing.assert_allclose(msg.facing, [0, -1, 0], atol=1e-7)


def test_zero_movement_while_walking_uses_facing():
    msg = task_command_to_planner(_command(movement=(0, 0, 0), facing=(1, 1, 0)))
    np.testing.assert_allclose(msg.movement, [np.sqrt(0.5), np.sqrt(0.5), 0], atol=1e-7)


@pytest.mark.parametrize(
    ("speed", "mode"),
    [(0.0, "IDLE"), (0.099, "IDLE"), (0.1, "SLOW_WALK"), (0.79, "SLOW_WALK"), (0.8, "WALK"),
     (2.49, "WALK"), (2.5, "RUN"), (7.0, "RUN")],
)
def test_mode_for_speed_follows_sonic_bands(speed, mode):
    assert mode_for_speed(speed) == LocomotionMode[mode]


def test_mode_from_speed_option_overrides_nav_mode():
    msg = task_command_to_planner(_command(mode=LocomotionMode.IDLE, speed=3.0), MappingConfig(mode_from_speed=True))
    assert msg.mode == LocomotionMode.RUN and msg.speed == pytest.approx(3.0)


def test_planner_yaw_offset_rotates_directions_into_sonic_frame():
    yaw = 0.6
    facing_world = rot_z(yaw) @ np.array([1.0, 0.0, 0.0])
    movement_world = rot_z(yaw) @ np.array([0.0, 1.0, 0.0])
    msg = task_command_to_planner(_command(facing=facing_world, movement=movement_world),
                                  MappingConfig(planner_yaw_in_world_rad=yaw))
    np.testing.assert_allclose(msg.facing, [1, 0, 0], atol=1e-6)
    np.testing.assert_allclose(msg.movement, [0, 1, 0], atol=1e-6)


@settings(max_examples=50, deadline=None)
@given(yaw=st.floats(-np.pi, np.pi), scale=st.floats(0.01, 100.0), tilt=st.floats(-5.0, 5.0))
def test_facing_is_always_a_planar_unit_vector_with_the_same_heading(yaw, scale, tilt):
    facing = np.array([scale * np.cos(yaw), scale * np.sin(yaw), tilt])
    msg = task_command_to_planner(_command(facing=facing))
    f = msg.facing.astype(float)
    assert f[2] == 0.0
    assert abs(np.linalg.norm(f) - 1.0) < 1e-6
    assert abs(np.arctan2(f[1], f[0]) - np.arctan2(np.sin(yaw), np.cos(yaw))) < 1e-5 or abs(abs(yaw) - np.pi) < 1e-5


def test_mapped_message_survives_the_wire():
    msg = task_command_to_planner(_command())
    assert decode_planner(encode_planner(msg)) == msg


def test_vr_targets_can_be_left_out():
    msg = task_command_to_planner(_command(), MappingConfig(send_vr_targets=False))
    assert msg.vr_position is None and msg.vr_orientation is None and msg.vr_compliance is None


def test_degenerate_inputs_raise_mapping_error():
    with pytest.raises(MappingError, match="facing"):
        task_command_to_planner(_command(facing=(0.0, 0.0, 1.0)))
    with pytest.raises(MappingError, match="speed"):
        task_command_to_planner(_command(speed=float("nan")))
    with pytest.raises(MappingError, match="base_height_m"):
        task_command_to_planner(_command(height=float("inf")))
    cmd = _command()
    bad = TaskSpaceCommand(T_pelvis_head=np.eye(3), T_pelvis_left_wrist=cmd.T_pelvis_left_wrist,
                           T_pelvis_right_wrist=cmd.T_pelvis_right_wrist, base_height_m=0.7, nav=cmd.nav)
    with pytest.raises(MappingError, match=r"T_pelvis_head must be a \(4, 4\)"):
        task_command_to_planner(bad)
