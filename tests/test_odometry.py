"""Tests for pipeline/estimation/odometry.py against the simulator's truth (sim/gait.py walking, sim/imu.py)."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from pipeline.estimation.odometry import LegOdometry, OdometryError
from pipeline.kinematics.g1 import G1Kinematics
from sim.g1_model import resolve_g1_mjcf
from sim.gait_harness import odometry_run, rally_commands

DT_S = 0.004  # gait and truth at 250 Hz
DEBUG_EVERY = 5  # g1_debug at 50 Hz, SONIC's control tick
CAMERA_EVERY = 8  # camera exposures at 31 Hz
CAMERA_OFFSET_S = 0.012  # exposure = stamp + 12 ms


@pytest.fixture(scope="module")
def kin() -> G1Kinematics:
    return G1Kinematics.from_mjcf(resolve_g1_mjcf().path)


def _simulate(kin, commands, duration_s, seed, *, camera_offset_known=True):
    run = odometry_run(kin, commands, duration_s, seed, dt_s=DT_S, debug_every=DEBUG_EVERY,
                       camera_every=CAMERA_EVERY, camera_offset_s=CAMERA_OFFSET_S,
                       camera_offset_known=camera_offset_known)  # fmt: skip
    _simulate.imu_error_max_deg = run.imu_error_max_deg
    return run.drift_m, run.distance_m, run.camera_errors_deg


@pytest.mark.parametrize("seed", [0, 1])
def test_odometry_drift_is_within_1_percent_of_the_distance_walked(kin, seed):
    drift, distance, _ = _simulate(kin, lambda t: (np.array([1.0, 0.0]), None), 6.0, seed)
    assert distance > 5.0
    assert drift <= 0.01 * distance, (drift, distance)


_rally = rally_commands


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
