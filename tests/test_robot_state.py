"""The pipeline's robot pose is its own estimate from g1_debug (IMU + leg odometry), tested against the simulator's truth.

The sonic executor (sim.sonic_executor: sim.gait's stepping legs, planted stance feet) walks;
eval (sim.evaluation.run_trial), the console's SimBackend and the real-robot G1Backend must hand the pipeline
the estimate, never the world's pose: a robot kidnapped by the test (its true pelvis and feet shifted at once,
which no planted foot or IMU can sense) must not make the pipeline's pose jump, while the distance it walks is
tracked to the issue's 1 %.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.estimation.robot_state import RobotStateConfig, RobotStateError, RobotStateEstimator
from pipeline.frames import matrix_to_quat_wxyz, quat_wxyz_to_matrix, rot_z, so3_log, yaw_of_matrix
from pipeline.perception.geometry import CameraMount
from pipeline.planning.command import LocomotionMode
from pipeline.sonic.protocol import PlannerMessage, encode_planner
from sim.sonic_executor import SonicExecutor

KIDNAP_AT_S = 1.5
KIDNAP_OFFSET_M = np.array([0.0, 0.3, 0.0])
WALK = PlannerMessage(mode=int(LocomotionMode.WALK), movement=np.array([1.0, 0.0, 0.0]), facing=np.array([1.0, 0.0, 0.0]),
                      speed=1.0, height=-1.0)  # fmt: skip


class KidnappedExecutor(SonicExecutor):
    """Walks on planted feet; from KIDNAP_AT_S the whole robot (pelvis and feet) stands 0.3 m to the left of where
    its gait put it: a jump of the truth that nothing on the robot can measure."""

    @property
    def fell(self) -> bool:  # these tests are about the poses handed to the pipeline, not about balance
        return False

    def _write_base_and_legs(self, world) -> None:
        super()._write_base_and_legs(world)
        if world.t_s >= KIDNAP_AT_S:
            T = world.base_pose()
            v, omega = world.base_velocity()
            world.set_base_state(T[:3, 3] + KIDNAP_OFFSET_M, matrix_to_quat_wxyz(T[:3, :3]), v, omega)


def _angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    return math.degrees(float(np.linalg.norm(so3_log(R_a.T @ R_b))))


@pytest.fixture(scope="module")
def world():
    from sim.world import SimWorld

    return SimWorld()


def _check_track(t, T_pipeline, T_true):
    """The pipeline's pose does not follow the kidnap, and tracks the distance walked (issue 15: <= 1 %)."""
    t = np.asarray(t)
    p_est = np.array([T[:3, 3] for T in T_pipeline])
    p_true = np.array([T[:3, 3] for T in T_true])
    k = int(np.searchsorted(t, KIDNAP_AT_S))
    assert 0 < k < len(t) - 10
    assert p_true[k, 1] - p_true[k - 1, 1] > 0.25  # the truth jumped ...
    assert np.linalg.norm(p_est[k] - p_est[k - 1]) < 0.05  # ... the pipeline's pose did not
    p_true_walked = p_true - np.where((t >= KIDNAP_AT_S)[:, None], KIDNAP_OFFSET_M, 0.0)
    distance = float(np.sum(np.linalg.norm(np.diff(p_true_walked[:, :2], axis=0), axis=1)))
    assert distance > 1.0
    drift = np.linalg.norm((p_est[-1] - p_est[0])[:2] - (p_true_walked[-1] - p_true_walked[0])[:2])
    assert drift <= 0.01 * distance, (drift, distance)
    assert abs(p_est[-1, 1] - p_true[-1, 1]) > 0.25  # so it is not the truth either


@pytest.mark.slow
def test_eval_hands_the_pipeline_the_estimate_not_the_truth(world):
    from sim.ball_machine import explicit_launch
    from sim.evaluation import EvalConfig, PipelineOutput, run_trial, trial_rng

    ex = KidnappedExecutor(world)
    seen = []

    class Walker:
        def reset(self):
            pass

        def step(self, inp):
            seen.append((inp.t_s, inp.T_world_pelvis.copy(), world.base_pose(), inp.q_joints.copy(), world.joint_q()))
            return PipelineOutput(planner_bytes=encode_planner(WALK) if inp.t_s > 0.2 else None, plan_valid=False,
                                  swing_active=False)  # fmt: skip

    launch = explicit_launch(np.array([20.0, 5.0, 1.0]), np.array([0.0, 0.0, 11.0]))  # up and down, far away
    config = EvalConfig(trials=1, max_trial_s=3.2)
    run_trial(world, ex, Walker(), launch, config, trial_rng(0, 0))
    t = [s[0] for s in seen]
    assert t[-1] > 3.0
    _check_track(t, [s[1] for s in seen], [s[2] for s in seen])
    # The joints are the encoders' (quantised, noisy), not the world's.
    assert not np.array_equal(seen[-1][3], seen[-1][4])
    assert np.abs(seen[-1][3] - seen[-1][4]).max() < 0.01


@pytest.mark.slow
def test_sim_backend_hands_the_runtime_the_estimate_and_back_projects_with_it(world):
    from cyboracket_console.runtime.backends import SimBackend, SimBackendConfig
    from pipeline.config import PipelineConfig

    world.reset()
    ex = KidnappedExecutor(world)
    backend = SimBackend(SimBackendConfig(perception="noisy"), PipelineConfig(), world=world, executor=ex)
    assert backend.estimator is not None
    backend.start()
    t, T_pipe, T_true, cam_err_deg, cam_vs_est = [], [], [], [], []
    while world.t_s < 4.7:  # a 4 m walk: most of the drift is the 1-3 cm of the first steps from standing
        if world.t_s > 0.2:
            backend.publish(WALK)
        backend.advance_to(world.t_s + 0.01)
        robot = backend.robot_state()
        t.append(world.t_s)
        T_pipe.append(robot.T_world_pelvis)
        T_true.append(world.base_pose())
        if abs(backend.estimator.latest.t_s - world.t_s) < 1e-9:  # a g1_debug sample of this instant
            T_cam = backend.estimator.T_world_camera(world.t_s)
            cam_err_deg.append(_angle_deg(T_cam[:3, :3], world.head_camera_pose()[:3, :3]))
        for s in backend.poll_camera():
            cam_vs_est.append(np.linalg.norm(s.T_world_camera[:3, 3] - robot.T_world_camera[:3, 3]))
    _check_track(t, T_pipe, T_true)
    assert len(cam_err_deg) > 100 and max(cam_err_deg) <= 0.5, max(cam_err_deg)  # from the IMU and the joints
    # The frames' camera pose is the estimate's (within a few cm of motion between stamp and state), not the truth
    # 0.3 m away after the kidnap.
    assert cam_vs_est and max(cam_vs_est[-50:]) < 0.06
    # After the robot is put back on the start spot (a new trial), the estimate starts there again.
    backend.executor.reset()
    backend.estimator.reset()
    backend.advance_to(world.t_s + 0.05)
    np.testing.assert_allclose(backend.robot_state().T_world_pelvis[:2, 3], [0.0, 0.0], atol=2e-3)


def test_the_ideal_executor_keeps_the_true_poses_as_the_upper_bound(world):
    from cyboracket_console.runtime.backends import SimBackend, SimBackendConfig
    from pipeline.config import PipelineConfig
    from sim.evaluation import robot_state_estimator
    from sim.executor import WholeBodyExecutor

    ex = WholeBodyExecutor(world)
    assert robot_state_estimator(world, ex) is None  # its feet slide: leg odometry has nothing to stand on
    backend = SimBackend(SimBackendConfig(perception="noisy"), PipelineConfig(), world=world, executor=ex)
    assert backend.estimator is None
    np.testing.assert_allclose(backend.robot_state().T_world_pelvis, world.base_pose())


def test_g1_debug_is_what_the_robot_measures(world):
    from sim.executor import WholeBodyExecutor
    from sim.sensors import EncoderConfig

    ex = WholeBodyExecutor(world)
    world.reset()
    ex.reset()
    world.step(20, pre_step=ex.pre_step)
    state = ex.g1_debug_state()
    assert "base_pos_world" not in state and not any("world" in k for k in state)
    R_true = world.base_pose()[:3, :3]
    R_imu = quat_wxyz_to_matrix(np.asarray(state["base_quat"]))
    # The IMU reports from its own heading zero (where it was switched on), with a small tilt error.
    yaw_offset = yaw_of_matrix(R_imu) - yaw_of_matrix(R_true)
    assert _angle_deg(rot_z(yaw_offset) @ R_true, R_imu) < 0.5
    assert _angle_deg(R_true, R_imu) > 0.0
    step = EncoderConfig().position_step_rad
    q = np.asarray(state["body_q"])
    np.testing.assert_allclose(q / step, np.round(q / step), atol=1e-6)  # the encoders' quantisation
    assert np.abs(q - world.joint_q()).max() < 5 * step


def test_g1_backend_estimates_from_g1_debug_only():
    from cyboracket_console.runtime.backends import G1Backend, G1BackendConfig
    from tests.fake_sonic import FakeSonicState, free_port, standing_state, wait_for
    from tests.test_faults import NoFramesCamera

    planner, state = free_port(), free_port()
    sonic = FakeSonicState(state)
    start = RobotStateConfig(start_x_m=-3.0, start_y_m=2.0, start_yaw_rad=0.5)
    backend = G1Backend(G1BackendConfig(sonic_host="127.0.0.1", planner_port=planner, state_port=state, robot_state=start),
                        camera_source=NoFramesCamera())  # fmt: skip
    try:
        assert wait_for(lambda: backend.robot_state() is not None, 10.0)
        sample = backend.robot_state()
        # The start spot and heading, though the IMU's quaternion is the identity (its own heading zero).
        np.testing.assert_allclose(sample.T_world_pelvis[:2, 3], [-3.0, 2.0], atol=1e-9)
        assert yaw_of_matrix(sample.T_world_pelvis[:3, :3]) == pytest.approx(0.5, abs=1e-9)
        # The height from the leg kinematics over the floor: straight legs, soles on the ground.
        sole_z = backend.kinematics.frame_pose(np.zeros(29), "left_ankle_roll_link")[2, 3] - 0.035
        assert sample.T_world_pelvis[2, 3] == pytest.approx(-sole_z, abs=0.005)
        assert sample.g1_debug is not None and "base_quat" in sample.g1_debug  # recorded as /sonic/g1_debug
        # Fields that are no measurement (SONIC's planner reference, a stray position) do not move it.
        sonic.state = {**standing_state(), "base_trans_target": [5.0, 5.0, 0.7], "base_pos_world": [5.0, 5.0, 0.7]}
        n = backend.state.received
        assert wait_for(lambda: backend.state.received > n + 3, 10.0)
        np.testing.assert_allclose(backend.robot_state().T_world_pelvis[:2, 3], [-3.0, 2.0], atol=1e-6)
        # The operator re-anchors: the estimate restarts there.
        backend.re_anchor(np.eye(4))
        assert wait_for(lambda: abs(backend.robot_state().T_world_pelvis[0, 3]) < 1e-9, 10.0)
    finally:
        backend.close()
        sonic.close()


def test_bad_samples_are_clear_errors():
    from pipeline.kinematics.g1 import G1Kinematics
    from sim.g1_model import resolve_g1_mjcf

    est = RobotStateEstimator(G1Kinematics.from_mjcf(resolve_g1_mjcf().path), CameraMount())
    with pytest.raises(RobotStateError, match="camera pose is unknown"):
        est.T_world_camera(0.0)
    with pytest.raises(RobotStateError, match="lacks base_ang_vel, body_dq"):
        est.update({"base_quat": [1, 0, 0, 0], "body_q": [0.0] * 29}, 0.0)
    with pytest.raises(RobotStateError, match="body_q must be 29"):
        est.update({"base_quat": [1, 0, 0, 0], "base_ang_vel": [0, 0, 0], "body_q": [0.0] * 12, "body_dq": [0.0] * 29}, 0.0)
    with pytest.raises(RobotStateError, match="anchor"):
        est.re_anchor(np.eye(3))


def test_robot_state_module_is_pure():
    import subprocess
    import sys

    code = (
        "import sys, pipeline.estimation.robot_state\n"
        "print(','.join(m for m in ('viser', 'fastapi', 'mujoco', 'zmq', 'sim') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == ""


def test_sensor_models_repeat_per_session_and_reject_bad_input():
    from sim.sensors import EncoderModel, G1Sensors, SensorConfig, SensorError

    def session(sensors):
        sensors.reset()
        return [sensors.sample(0.02 * k, np.eye(3), np.zeros(3), np.zeros(29), np.zeros(29))[0].base_quat for k in range(1, 4)]

    a, b = G1Sensors(SensorConfig(seed=3)), G1Sensors(SensorConfig(seed=3))
    np.testing.assert_array_equal(session(a), session(b))  # same seed and session count: same readings
    first = session(a)
    assert not np.allclose(first[0], session(a)[0])  # a new session switches the IMU on again: a new heading zero
    reading = a.sample(0.06, np.eye(3), np.zeros(3), np.zeros(29), np.zeros(29))
    assert a.sample(0.06, np.eye(3), np.zeros(3), np.zeros(29), np.zeros(29)) is reading  # one instant, one reading
    with pytest.raises(SensorError, match="one shape"):
        EncoderModel().measure(np.zeros(29), np.zeros(12))
    with pytest.raises(SensorError, match="finite"):
        EncoderModel().measure(np.full(29, np.nan), np.zeros(29))
