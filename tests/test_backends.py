"""Backends: the sim backend honours the RobotBackend protocol, camera rate and latency, safe stop; clock sync and pelvis pose."""
import numpy as np
import pytest

from cyboracket_console.runtime.backends import (
    BackendError,
    ClockSync,
    RobotBackend,
    SimBackend,
    SimBackendConfig,
)
from pipeline.frames import matrix_to_quat_wxyz, rot_z
from pipeline.sonic.safety import safe_hold_message


@pytest.fixture(scope="module")
def backend():
    b = SimBackend(SimBackendConfig(perception="truth", camera_latency_s=0.02))
    yield b
    b.close()


def test_sim_backend_is_a_robot_backend(backend):
    assert isinstance(backend, RobotBackend)


def test_camera_frames_at_the_camera_rate_with_the_latency(backend):
    t0 = backend.now_s()
    backend.poll_camera()
    samples = []
    for k in range(1, 101):
        backend.advance_to(t0 + k * 0.01)
        samples += backend.poll_camera()
    assert len(samples) == pytest.approx(60, abs=1)  # 1 s at 60 Hz
    for s in samples:
        assert s.t_arrival_s - s.t_s == pytest.approx(0.02)
        assert s.t_arrival_s <= backend.now_s() + 1e-9
    assert backend.now_s() == pytest.approx(t0 + 1.0, abs=1e-6)


def test_truth_measurement_is_the_true_ball_and_camera_pose_is_optical(backend):
    backend.world.set_ball(np.array([4.0, 0.0, 1.2]), np.zeros(3))
    backend.advance_to(backend.now_s() + 0.05)
    s = [x for x in backend.poll_camera() if x.measurement is not None][-1]
    np.testing.assert_allclose(s.measurement[0], s.truth_world, atol=1e-9)
    robot = backend.robot_state()
    z_cam = robot.T_world_camera[:3, 2]
    assert z_cam[0] > 0.9  # optical axis looks down the court (+x)
    backend.world.park_ball()


def test_safe_stop_sends_the_hold_message(backend):
    backend.safe_stop()
    backend.advance_to(backend.now_s() + 0.1)  # past the executor's command latency
    held = backend.executor.active
    ref = safe_hold_message(backend.world.base_pose()[:3, 0])
    assert held.mode == ref.mode == 0
    np.testing.assert_allclose(held.vr_position, ref.vr_position, atol=1e-6)


def test_bad_perception_mode():
    with pytest.raises(BackendError, match="perception"):
        SimBackendConfig(perception="psychic")


def test_clock_sync_recovers_the_offset_from_the_fastest_frame():
    sync = ClockSync()
    rng = np.random.default_rng(0)
    offset = 1234.5  # monotonic - camera clock
    for i in range(50):
        t_cap = i * 0.016
        delay = 0.003 + rng.exponential(0.004)
        t_local = sync.to_local(t_cap, t_cap + offset + delay)
    assert t_local - (t_cap + offset) == pytest.approx(0.003, abs=0.002)


