"""Simulated pelvis IMU of the G1: the orientation quaternion and angular rate SONIC's g1_debug reports, with
the errors of a real MEMS IMU and its attitude filter.

The G1's pelvis IMU (site ``imu`` of Unitree's MJCF, at the pelvis origin) reports a fused orientation
(``base_quat``) and the gyro rate (``base_ang_vel``, body axes). Unitree publishes no noise figures for it,
so the defaults are those of a typical MEMS unit, Bosch's BMI088 (datasheet BST-BMI088-DS001, rev. 1.9):
gyro output noise 0.014 deg/s/sqrt(Hz), bias instability 2 deg/h, accelerometer zero-g offset +/-20 mg before
calibration. An attitude filter references roll and pitch to gravity, so their error is a bounded offset
plus noise; yaw has no reference (no magnetometer on a court) and drifts with the residual gyro bias.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from pipeline.frames import matrix_to_quat_wxyz, rot_z, so3_exp


class ImuError(ValueError):
    """Bad input to the IMU model: a non-rotation, non-finite rate or a non-positive time step."""


@dataclass(frozen=True, kw_only=True)
class ImuConfig:
    """Error model of the pelvis IMU (one value per axis, drawn once per session where it says bias).

    gyro_noise_density_radps_rthz: gyro white noise [rad/s/sqrt(Hz)] (BMI088: 0.014 deg/s/sqrt(Hz))
    gyro_bias_sigma_radps: residual gyro bias after the standstill calibration at power-on [rad/s]; 0.01 deg/s,
        five times the BMI088's 2 deg/h bias instability to leave room for temperature drift
    tilt_bias_sigma_rad: roll/pitch offset of the fused attitude [rad]; 0.15 deg: a 2.6 mg residual
        accelerometer offset after factory calibration (the raw zero-g offset is +/-20 mg, i.e. 1.1 deg)
    tilt_noise_sigma_rad: white noise on the reported roll and pitch [rad] (0.02 deg)
    initial_yaw_rad: heading of the IMU's yaw zero in the world [rad] (where it was switched on); None: random
    """

    gyro_noise_density_radps_rthz: float = math.radians(0.014)
    gyro_bias_sigma_radps: float = math.radians(0.01)
    tilt_bias_sigma_rad: float = math.radians(0.15)
    tilt_noise_sigma_rad: float = math.radians(0.02)
    initial_yaw_rad: float | None = None


class ImuReading(NamedTuple):
    """What g1_debug carries from the IMU: ``base_quat`` (wxyz) and ``base_ang_vel`` (body axes, rad/s)."""

    base_quat: np.ndarray
    base_ang_vel: np.ndarray


class ImuModel:
    """Turns the true pelvis orientation and body rate into what the G1's IMU reports."""

    def __init__(self, config: ImuConfig | None = None, rng: np.random.Generator | None = None) -> None:
        self.config = cfg = config or ImuConfig()
        self.rng = rng or np.random.default_rng()
        self.gyro_bias = self.rng.normal(0.0, cfg.gyro_bias_sigma_radps, 3)  # (3,) body axes [rad/s]
        self.tilt_bias = self.rng.normal(0.0, cfg.tilt_bias_sigma_rad, 2)  # roll, pitch offsets [rad]
        self.yaw_zero = cfg.initial_yaw_rad if cfg.initial_yaw_rad is not None else float(self.rng.uniform(-math.pi, math.pi))
        self.yaw_drift_rad = 0.0

    def measure(self, dt_s: float, R_world_pelvis: np.ndarray, omega_body_radps: np.ndarray) -> ImuReading:
        """One IMU sample after ``dt_s`` [s] of motion; the heading error integrates the gyro's z error."""
        cfg = self.config
        R = np.asarray(R_world_pelvis, dtype=float)
        w = np.asarray(omega_body_radps, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6):
            raise ImuError(f"R_world_pelvis must be a (3, 3) rotation, got shape {R.shape}")
        if w.shape != (3,) or not np.all(np.isfinite(w)):
            raise ImuError(f"omega_body_radps must be 3 finite values, got {w!r}")
        if not dt_s > 0.0:
            raise ImuError(f"dt_s must be positive, got {dt_s}")
        noise = self.rng.normal(0.0, cfg.gyro_noise_density_radps_rthz / math.sqrt(dt_s), 3)
        gyro = w + self.gyro_bias + noise
        # The attitude filter integrates the gyro about the vertical: its error there accumulates.
        z_body_in_world = R[2, :]  # world z in body axes
        self.yaw_drift_rad += float(z_body_in_world @ (gyro - w)) * dt_s
        tilt = self.tilt_bias + self.rng.normal(0.0, cfg.tilt_noise_sigma_rad, 2)
        # Reported relative to the IMU's own yaw zero (its heading at power-on), with the drift and tilt errors.
        R_meas = rot_z(self.yaw_drift_rad - self.yaw_zero) @ so3_exp(np.array([tilt[0], tilt[1], 0.0])) @ R
        return ImuReading(matrix_to_quat_wxyz(R_meas), gyro)
