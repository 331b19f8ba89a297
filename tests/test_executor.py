"""The SONIC stand-in realises planner messages: VR wrist targets through IK + PD, base in its speed band."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.frames import matrix_to_quat_wxyz
from pipeline.planning.command import LocomotionMode
from pipeline.sonic.protocol import PlannerMessage, encode_planner
from sim.executor import SPEED_BANDS_MPS, ExecutorConfig, WholeBodyExecutor, planar_velocity_command
from sim.world import SimWorld


@pytest.fixture(scope="module")
def rig():
    world = SimWorld()
    return world, WholeBodyExecutor(world)


def _vr_message(kin, q_left_right_head, mode=0, movement=(0, 0, 0), speed=-1.0, facing=(1, 0, 0)) -> PlannerMessage:
    pts = kin.sonic_vr_points(q_left_right_head)
    poses = (pts.T_pelvis_left_wrist, pts.T_pelvis_right_wrist, pts.T_pelvis_head)
    return PlannerMessage(
        mode=mode, movement=list(movement), facing=list(facing), speed=speed, height=-1.0,
        vr_position=np.concatenate([T[:3, 3] for T in poses]),
        vr_orientation=np.concatenate([matrix_to_quat_wxyz(T[:3, :3]) for T in poses]),
        vr_compliance=[0.5, 0.5, 0.0],
    )  # fmt: skip


def _right_vr_point_in_pelvis(world) -> np.ndarray:
    T = world.body_pose(world.model.body("right_wrist_yaw_link").id)
    p_world = T[:3, :3] @ np.array([0.18, 0.025, 0.0]) + T[:3, 3]
    return (np.linalg.inv(world.base_pose()) @ np.append(p_world, 1.0))[:3]


def test_commanded_wrist_target_reached_within_3cm_in_half_a_second(rig):
    world, ex = rig
    world.reset()
    ex.reset()
    q_goal = ex.kin.ready_q()
    q_goal[ex.kin.joint_index("right_shoulder_pitch_joint")] -= 0.5
    q_goal[ex.kin.joint_index("right_shoulder_roll_joint")] += 0.3
    q_goal[ex.kin.joint_index("right_elbow_joint")] -= 0.3
    target = ex.kin.sonic_vr_points(q_goal).T_pelvis_right_wrist[:3, 3]
    start_error = np.linalg.norm(_right_vr_point_in_pelvis(world) - target)
    assert start_error > 0.2  # a real move, not a no-op
    ex.receive(encode_planner(_vr_message(ex.kin, q_goal)), world.t_s)
    world.step(int(round(0.5 / world.timestep_s)), pre_step=ex.pre_step)
    assert np.linalg.norm(_right_vr_point_in_pelvis(world) - target) < 0.03
    # Torques stayed inside the G1's limits (actuatorfrcrange).
    limits = world.model.actuator_forcerange[:, 1]
    assert np.all(np.abs(world.data.actuator_force) <= limits + 1e-6)


def test_walk_command_moves_base_in_band_with_acceleration_limit(rig):
    world, ex = rig
    world.reset()
    ex.reset()
    cfg: ExecutorConfig = ex.config
    msg = _vr_message(ex.kin, ex.kin.ready_q(), mode=int(LocomotionMode.WALK), movement=(0, 1, 0), speed=5.0)
    ex.receive(encode_planner(msg), world.t_s)
    world.step(100, pre_step=ex.pre_step)  # 0.1 s: 40 ms latency then at most 4 m/s^2
    v, _ = world.base_velocity()
    assert np.linalg.norm(v[:2]) <= cfg.max_accel_mps2 * (0.1 - cfg.command_latency_s + world.timestep_s) + 1e-6
    world.step(900, pre_step=ex.pre_step)
    v, _ = world.base_velocity()
    # (within one step's physics nudge: the base is rewritten before every step, not after)
    np.testing.assert_allclose(v[:2], [0.0, SPEED_BANDS_MPS[LocomotionMode.WALK][1]], atol=0.01)
    assert world.base_pose()[1, 3] > 1.0  # moved left by more than a metre


def test_speed_is_clipped_to_mode_band_and_idle_stands():
    msg = PlannerMessage(mode=int(LocomotionMode.SLOW_WALK), movement=[1, 0, 0], facing=[1, 0, 0], speed=3.0)
    np.testing.assert_allclose(planar_velocity_command(msg), [0.8, 0.0])
    idle = PlannerMessage(mode=int(LocomotionMode.IDLE), movement=[1, 0, 0], facing=[1, 0, 0], speed=3.0)
    np.testing.assert_allclose(planar_velocity_command(idle), [0.0, 0.0])


def test_no_message_for_a_second_drops_to_idle(rig):
    world, ex = rig
    world.reset()
    ex.reset()
    msg = _vr_message(ex.kin, ex.kin.ready_q(), mode=int(LocomotionMode.WALK), movement=(1, 0, 0), speed=1.0)
    ex.receive(encode_planner(msg), world.t_s)
    world.step(500, pre_step=ex.pre_step)
    assert ex.active is not None
    world.step(1000, pre_step=ex.pre_step)
    assert ex.active is None


def test_g1_debug_state_has_sonic_keys(rig):
    world, ex = rig
    state = ex.g1_debug_state()
    for key in ("base_quat", "base_ang_vel", "body_q", "body_dq", "body_torso_quat"):
        assert key in state
    assert len(state["body_q"]) == 29 and len(state["base_quat"]) == 4


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_executor_process_consumes_planner_bytes_and_publishes_g1_debug():
    import threading
    import time

    import zmq

    from pipeline.sonic.state import decode_g1_debug
    from sim.executor_process import ExecutorProcess

    cmd_port, state_port = _free_port(), _free_port()
    ctx = zmq.Context()
    pub = ctx.socket(zmq.PUB)
    pub.bind(f"tcp://127.0.0.1:{cmd_port}")
    proc = ExecutorProcess(zmq_port=cmd_port, state_port=state_port, camera_port=None, launch_period_s=0.0)
    sub = ctx.socket(zmq.SUB)
    sub.connect(f"tcp://127.0.0.1:{state_port}")
    sub.setsockopt(zmq.SUBSCRIBE, b"g1_debug")
    runner = threading.Thread(target=proc.run, kwargs={"duration_s": 0.6})
    runner.start()
    states = []
    msg = PlannerMessage(mode=int(LocomotionMode.SLOW_WALK), movement=[1, 0, 0], facing=[1, 0, 0], speed=0.5)
    while runner.is_alive():
        pub.send(encode_planner(msg))
        try:
            while True:
                states.append(decode_g1_debug(sub.recv(zmq.NOBLOCK)))
        except zmq.Again:
            pass
        time.sleep(0.01)
    runner.join()
    try:
        assert proc.planner_received > 0 and proc.bad_messages == 0
        assert states and len(states[-1]["body_q"]) == 29
        assert proc.world.base_pose()[0, 3] > 0.02  # it walked forward on our command
    finally:
        proc.close()
        pub.close(0)
        sub.close(0)
        ctx.term()


def _track_scripted_move(world, ex, q_from, q_to, duration_s: float, hold_s: float = 0.15) -> tuple[float, float]:
    """Stream VR targets of a minimum-jerk joint move at 100 Hz; (max, final) right VR point error [m]."""
    world.reset()
    ex.reset()
    world.data.qpos[world.joint_qadr] = q_from
    ex.q_target = q_from.copy()
    errors = []
    n_ticks = int(round((duration_s + hold_s) / 0.01))
    for k in range(n_ticks):
        t = world.t_s
        tau = min(max(t / duration_s, 0.0), 1.0)
        s = tau**3 * (10 - 15 * tau + 6 * tau * tau)
        q = q_from + s * (q_to - q_from)
        ex.receive(encode_planner(_vr_message(ex.kin, q)), t - ex.config.command_latency_s)  # effective now
        world.step(10, pre_step=ex.pre_step)
        tau_now = min(world.t_s / duration_s, 1.0)
        s_now = tau_now**3 * (10 - 15 * tau_now + 6 * tau_now * tau_now)
        target = ex.kin.sonic_vr_points(q_from + s_now * (q_to - q_from)).T_pelvis_right_wrist[:3, 3]
        errors.append(float(np.linalg.norm(_right_vr_point_in_pelvis(world) - target)))
        limits = world.model.actuator_forcerange[:, 1]
        assert np.all(np.abs(world.data.actuator_force) <= limits + 1e-6)
    return max(errors), errors[-1]


def test_computed_torque_tracks_a_fast_stroke_within_torque_limits(rig):
    """A 0.3 s shoulder/elbow stroke (0.52 m, peak hand speed 3.3 m/s): with the inverse-dynamics feed-forward the
    right VR point stays within 6 cm of the moving reference; PD alone lags by more than twice as much."""
    world, ex = rig
    q_from = ex.kin.ready_q()
    q_to = q_from.copy()
    for name, dq in (("right_shoulder_pitch_joint", -0.9), ("right_shoulder_yaw_joint", 0.5), ("right_elbow_joint", -0.5)):
        q_to[ex.kin.joint_index(name)] += dq
    ex_ff = WholeBodyExecutor(world, ExecutorConfig(torque_feedforward=True), kinematics=ex.kin)
    err_ff, final_ff = _track_scripted_move(world, ex_ff, q_from, q_to, 0.3)
    ex_pd = WholeBodyExecutor(world, ExecutorConfig(torque_feedforward=False), kinematics=ex.kin)
    err_pd, _ = _track_scripted_move(world, ex_pd, q_from, q_to, 0.3)
    ex.reset()
    assert final_ff < 0.02
    assert err_ff < 0.06
    assert err_pd > 2.0 * err_ff


def test_waist_turn_carrying_a_fixed_arm_moves_the_racket_on_a_circle_about_the_waist(rig):
    """A stroke given as the contact pose turned about the waist axis (head turning along) is realised by the
    waist with the arm held: the arm reference stays put and the racket centre keeps its radius and height
    about the vertical waist axis while it sweeps 0.8 rad."""
    from pipeline.planning.intercept import CONTACT_ARM_POSTURE, RACKET_CENTRE_IN_WRIST_M

    world, ex = rig
    world.reset()
    ex.reset()
    kin = ex.kin
    q0 = kin.q_from_named(CONTACT_ARM_POSTURE, kin.ready_q())
    yaw = kin.joint_index("waist_yaw_joint")
    world.data.qpos[world.joint_qadr] = q0
    ex.q_target = q0.copy()
    arm = [kin.joint_index(n) for n in CONTACT_ARM_POSTURE]
    body = world.model.body("right_wrist_yaw_link").id
    radii, heights, angles, arm_refs = [], [], [], []
    for k in range(60):  # 0.6 s at 100 Hz: hold 0.1 s, turn by -0.8 rad in 0.4 s, hold
        t = world.t_s
        s = min(max((t - 0.1) / 0.4, 0.0), 1.0)
        q = q0.copy()
        q[yaw] = -0.8 * s * s * (3.0 - 2.0 * s)
        ex.receive(encode_planner(_vr_message(kin, q)), t - ex.config.command_latency_s)
        world.step(10, pre_step=ex.pre_step)
        if k >= 5:
            T = np.linalg.inv(world.base_pose()) @ world.body_pose(body)
            p = T[:3, :3] @ np.array(RACKET_CENTRE_IN_WRIST_M) + T[:3, 3]
            radii.append(float(np.hypot(p[0], p[1])))
            heights.append(float(p[2]))
            angles.append(float(np.arctan2(p[1], p[0])))
            arm_refs.append(ex.q_target[arm].copy())
    assert angles[0] - angles[-1] > 0.7  # the racket really swept (turning right)
    assert max(radii) - min(radii) < 0.03
    assert max(heights) - min(heights) < 0.03
    arm_refs = np.array(arm_refs)
    assert np.max(np.abs(arm_refs - arm_refs[0])) < 0.05  # the arm is carried, not re-solved onto other branches
