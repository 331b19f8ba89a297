"""Tests for pipeline/estimation/odometry.py against the simulator's truth (sim/gait.py walking, sim/imu.py)."""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from pipeline.estimation.odometry import LegOdometry, OdometryConfig, OdometryError
from pipeline.kinematics.g1 import G1Kinematics
from pipeline.perception.geometry import CameraMount
from sim.g1_model import resolve_g1_mjcf
from sim.gait import GaitGenerator
from sim.gait_harness import walk
from sim.imu import ImuConfig, ImuModel

DT_S = 0.004  # gait and truth at 250 Hz
DEBUG_EVERY = 5  # g1_debug at 50 Hz, SONIC's control tick
CAMERA_EVERY = 8  # camera exposures at 31 Hz
CAMERA_OFFSET_S = 0.012  # exposure = stamp + 12 ms


@pytest.fixture(scope="module")
def kin() -> G1Kinematics:
    return G1Kinematics.from_mjcf(resolve_g1_mjcf().path)


def _log_so3(R):
    cos = float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    angle = math.acos(cos)
    if angle < 1e-9:
        return np.zeros(3)
    return np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2.0 * math.sin(angle)) * angle


def _simulate(kin, commands, duration_s, seed, *, camera_offset_known=True):
    """Walk with the gait (the truth), measure with the IMU model, estimate with the odometry."""
    gait = GaitGenerator(kin)
    samples = walk(gait, commands, duration_s, dt=DT_S)
    rng = np.random.default_rng(seed)
    imu = ImuModel(ImuConfig(), rng)
    iw = kin.joint_index("waist_yaw_joint")
    isp = kin.joint_index("right_shoulder_pitch_joint")
    q_ready = kin.ready_q()
    qs = []
    for k, s in enumerate(samples):  # the upper body moves too: waist and arm, as in a rally
        q = gait.apply_legs(q_ready, s.gait.q_legs)
        q[iw] = 0.3 * math.sin(2 * math.pi * 0.8 * k * DT_S)
        q[isp] = -0.4 + 0.3 * math.sin(2 * math.pi * 1.3 * k * DT_S)
        qs.append(q)
    qs = np.array(qs)
    dqs = np.gradient(qs, DT_S, axis=0)
    T_true = [s.gait.T_world_pelvis for s in samples]
    odo = LegOdometry(kin, OdometryConfig(camera_time_offset_s=CAMERA_OFFSET_S if camera_offset_known else 0.0))
    first = imu.measure(DT_S, T_true[0][:3, :3], np.zeros(3))
    odo.reset(T_true[0], first.base_quat, 0.0)
    mount = CameraMount()
    cam_errors, pending, imu_errors = [], [], []
    R_prev = T_true[0][:3, :3]
    for k in range(1, len(samples)):
        R = T_true[k][:3, :3]
        omega = _log_so3(R_prev.T @ R) / DT_S
        R_prev = R
        reading = imu.measure(DT_S, R, omega)
        t = k * DT_S
        if k % CAMERA_EVERY == 0:
            pending.append((t - CAMERA_OFFSET_S, T_true[k] @ kin.T_pelvis_camera(qs[k], mount)))
        if k % DEBUG_EVERY == 0:
            state = {"base_quat": reading.base_quat, "base_ang_vel": reading.base_ang_vel,
                     "body_q": qs[k], "body_dq": dqs[k]}  # fmt: skip
            est = odo.update_from_g1_debug(state, t)
            imu_errors.append(math.degrees(np.linalg.norm(_log_so3(est.T_world_pelvis[:3, :3].T @ R))))
            # Frames are looked up once the IMU sample after their exposure has arrived.
            while pending and pending[0][0] + CAMERA_OFFSET_S <= t:
                stamp, T_cam_true = pending.pop(0)
                T_cam = odo.T_world_camera(stamp, mount)
                cam_errors.append(math.degrees(np.linalg.norm(_log_so3(T_cam[:3, :3].T @ T_cam_true[:3, :3]))))
    T_est, _ = odo.T_world_pelvis_at(samples[-1].gait.t_s)
    drift = float(np.linalg.norm(T_est[:2, 3] - T_true[-1][:2, 3]))
    path = np.array([s.ref.p_world_xy for s in samples])
    distance = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    _simulate.imu_error_max_deg = max(imu_errors)  # the IMU's own attitude error (after the yaw alignment)
    return drift, distance, np.array(cam_errors)


@pytest.mark.parametrize("seed", [0, 1])
def test_odometry_drift_is_within_1_percent_of_the_distance_walked(kin, seed):
    drift, distance, _ = _simulate(kin, lambda t: (np.array([1.0, 0.0]), None), 6.0, seed)
    assert distance > 5.0
    assert drift <= 0.01 * distance, (drift, distance)


def _rally(t):
    """10 s of tennis footwork facing the net: shuffles left and right, a step in and back, a short sprint."""
    phases = [(1.2, (0.0, 0.4)), (1.2, (0.0, -0.4)), (1.0, (0.8, 0.0)), (1.0, (-0.6, 0.0)),
              (1.2, (0.0, -0.4)), (1.0, (1.5, 0.0)), (1.0, (-0.8, 0.2)), (2.4, (0.0, 0.0))]  # fmt: skip
    t_end = 0.0
    for duration, v in phases:
        t_end += duration
        if t < t_end:
            return np.array(v), 0.0
    return np.zeros(2), 0.0


@pytest.mark.parametrize("seed", [0, 1])
def test_odometry_drift_over_a_10s_rally_is_within_3cm(kin, seed):
    drift, distance, _ = _simulate(kin, _rally, 10.0, seed)
    assert distance > 2.0
    assert drift <= 0.03, (drift, distance)


def test_camera_orientation_error_is_within_half_a_degree(kin):
    # The IMU's tilt offset (0.15 deg per axis, drawn per session) dominates; over six sessions 95 % of the
    # frames are within 0.5 deg, and in each the estimator adds at most 0.2 deg to the IMU's own error
    # (interpolation between 50 Hz samples, joint-rate extrapolation, the 12 ms offset).
    pooled = []
    for seed in range(6):
        _, _, errors = _simulate(kin, _rally, 5.0, seed)
        assert len(errors) > 120
        assert errors.max() <= _simulate.imu_error_max_deg + 0.2, (seed, errors.max(), _simulate.imu_error_max_deg)
        pooled.append(errors)
    pooled = np.concatenate(pooled)
    assert np.percentile(pooled, 95) <= 0.5, np.percentile(pooled, [50, 95, 100])


def test_the_camera_to_imu_offset_matters(kin):
    # Ignoring the 12 ms offset, the head's motion in that time (walking, waist turning at up to
    # 1.5 rad/s) shows as orientation error: the lookup by the exposure time is what removes it.
    _, _, with_offset = _simulate(kin, _rally, 4.0, seed=3)
    _, _, without = _simulate(kin, _rally, 4.0, seed=3, camera_offset_known=False)
    assert np.percentile(without, 95) > 2.0 * np.percentile(with_offset, 95)


def test_bad_input_is_rejected(kin):
    odo = LegOdometry(kin)
    with pytest.raises(OdometryError):
        odo.update(0.0, [1, 0, 0, 0], np.zeros(3), np.zeros(29), np.zeros(29))  # no reset
    odo.reset(np.eye(4), [1, 0, 0, 0])
    with pytest.raises(OdometryError):
        odo.update_from_g1_debug({"base_quat": [1, 0, 0, 0]}, 0.1)
    with pytest.raises(OdometryError):
        odo.update(0.1, [1, 0, 0, 0], np.zeros(3), np.zeros(12), np.zeros(29))


def test_odometry_module_is_pure():
    code = (
        "import sys, pipeline.estimation.odometry\n"
        "print(','.join(m for m in ('viser', 'fastapi', 'mujoco', 'zmq') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == ""
