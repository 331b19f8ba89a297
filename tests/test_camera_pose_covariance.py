"""The measurement covariance gains the camera pose's error (paper eq. meas_cov with the pose terms): checked against
its geometry, against sampled pose errors, and by what it does to the EKF's gate on a head camera whose orientation
estimate is off by a few tenths of a degree."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.estimation.ekf import BallFilter, EkfConfig
from pipeline.frames import so3_exp
from pipeline.perception.geometry import add_camera_pose_covariance

G = 9.81


def test_a_rotation_error_spreads_a_point_across_its_ray_by_range_times_angle():
    c = np.array([0.0, 0.0, 1.5])
    p = c + np.array([10.0, 0.0, 0.0])
    R = add_camera_pose_covariance(p, np.zeros((3, 3)), c, rotation_sigma_rad=0.01, position_sigma_m=0.0)
    np.testing.assert_allclose(R, np.diag([0.0, 0.1**2, 0.1**2]), atol=1e-12)  # 10 m x 0.01 rad across, 0 along
    R = add_camera_pose_covariance(p, np.eye(3) * 1e-4, c, rotation_sigma_rad=0.0, position_sigma_m=0.02)
    np.testing.assert_allclose(R, np.eye(3) * (1e-4 + 4e-4), atol=1e-12)


def test_the_term_is_the_covariance_of_sampled_small_rotations_about_the_camera():
    rng = np.random.default_rng(0)
    c = np.array([0.5, -0.2, 1.4])
    p = np.array([7.0, 2.0, 0.6])
    sigma = 0.005
    moved = np.array([c + so3_exp(rng.normal(0.0, sigma, 3)) @ (p - c) for _ in range(20000)])
    sample = np.cov(moved.T)
    model = add_camera_pose_covariance(p, np.zeros((3, 3)), c, sigma, 0.0)
    np.testing.assert_allclose(sample, model, atol=0.05 * np.abs(model).max())


@pytest.mark.parametrize("with_pose_term", [True, False])
def test_the_gate_keeps_a_ball_seen_from_a_camera_with_orientation_error(with_pose_term):
    """A dragged ball 8-12 m from the camera, 60 Hz, 3 mm pixel-level noise, and a camera orientation estimate off
    by 0.3 deg per axis (fresh each frame). The gate (0.997) should reject about 0.3 % of such measurements when
    their covariance holds the pose error; with pixel noise alone it rejects many and resets the track."""
    from pipeline.estimation.dynamics import BallModel

    model = BallModel()
    rng = np.random.default_rng(3)
    sigma_rot, sigma_pix = np.radians(0.3), 0.003
    c = np.array([0.0, 0.0, 1.5])
    ekf = BallFilter(EkfConfig(gate_confidence=0.997))
    p, v = np.array([12.0, 0.5, 1.3]), np.array([-8.0, 0.0, 2.5])
    gated = n = 0
    for k in range(36):
        t = k / 60.0
        if k:
            for _ in range(50):
                a = np.array([0.0, 0.0, -G]) - (model.k1_per_s + model.k2_per_m * np.linalg.norm(v)) * v
                p, v = p + v / 3000.0 + 0.5 * a / 3000.0**2, v + a / 3000.0
        z = c + so3_exp(rng.normal(0.0, sigma_rot, 3)) @ (p - c) + rng.normal(0.0, sigma_pix, 3)
        R = np.eye(3) * sigma_pix**2
        if with_pose_term:
            R = add_camera_pose_covariance(z, R, c, sigma_rot, 0.0)
        step = ekf.step(t, z, R)
        if k >= 5:  # after the track is up
            n += 1
            gated += step.reason == "gated"
    if with_pose_term:
        assert gated <= 1
    else:
        assert gated >= 0.3 * n
