"""What the simulated G1's sensors report: the pelvis IMU (sim.imu), the joint encoders, and the camera's stamp.

The executor's ``g1_debug_state`` publishes these instead of the world's truth, so the pipeline gets what the
robot has: ``base_quat`` / ``base_ang_vel`` from the IMU model, ``body_q`` / ``body_dq`` from the encoder model.

- Joint encoders: Unitree publishes no resolution or noise for the G1's joint encoders (its product page says
  "dual encoders"). The model takes a 14-bit absolute magnetic encoder on the joint side (the class of ams'
  AS5047P, datasheet: 14-bit, 16384 steps per turn, i.e. 0.38 mrad), read with white noise of one step RMS;
  the joint velocity is the motor driver's filtered difference of encoder readings, white noise of
  ``velocity_noise_radps``.
- Head camera stamp: librealsense's frame timestamp (``RS2_FRAME_METADATA_FRAME_TIMESTAMP``) marks the start of
  the readout, after the exposure; the middle of the exposure, which the pipeline must look the camera pose up
  at, is earlier by half the exposure (``RS2_FRAME_METADATA_SENSOR_TIMESTAMP`` is that middle). The simulated
  frames carry ``t_stamp = t_exposure + CAMERA_STAMP_DELAY_S``; the pipeline's camera-to-IMU offset
  (pipeline.estimation.odometry.OdometryConfig.camera_time_offset_s) undoes it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.imu import ImuConfig, ImuModel, ImuReading

CAMERA_STAMP_DELAY_S = 0.005  # half of a 10 ms exposure (D455 at 100 Hz outdoors): stamp - exposure middle [s]


class SensorError(ValueError):
    """Bad input to a sensor model (wrong joint count, non-finite values)."""


@dataclass(frozen=True, kw_only=True)
class EncoderConfig:
    """Joint encoder model (see the module docstring for the sources).

    position_step_rad: quantisation step [rad] (14 bits per turn: 2 pi / 16384)
    position_noise_rad: white noise on a reading [rad] (one step RMS)
    velocity_noise_radps: white noise on the joint velocity [rad/s] (a 1 kHz difference of 1-step noisy
        readings through the driver's low-pass: about 0.02 rad/s)
    """

    position_step_rad: float = 2.0 * math.pi / 16384
    position_noise_rad: float = 2.0 * math.pi / 16384
    velocity_noise_radps: float = 0.02


class EncoderModel:
    """Measured joints from the true ones: noise, then quantisation."""

    def __init__(self, config: EncoderConfig | None = None, rng: np.random.Generator | None = None) -> None:
        self.config = config or EncoderConfig()
        self.rng = rng or np.random.default_rng()

    def measure(self, q_rad: np.ndarray, dq_radps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(body_q, body_dq) as the encoders report them, same shapes as the inputs [rad, rad/s]."""
        q = np.asarray(q_rad, dtype=float)
        dq = np.asarray(dq_radps, dtype=float)
        if q.shape != dq.shape or not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
            raise SensorError(f"joint positions and velocities must be finite and of one shape, got {q.shape} and {dq.shape}")
        cfg = self.config
        q_noisy = q + self.rng.normal(0.0, cfg.position_noise_rad, q.shape)
        q_meas = np.round(q_noisy / cfg.position_step_rad) * cfg.position_step_rad if cfg.position_step_rad > 0 else q_noisy
        return q_meas, dq + self.rng.normal(0.0, cfg.velocity_noise_radps, dq.shape)


@dataclass(frozen=True, kw_only=True)
class SensorConfig:
    """imu: the pelvis IMU's error model (sim.imu); encoders: the joint encoders'; seed: the sensors' noise
    stream (each ``G1Sensors.reset`` draws a new IMU bias and heading zero from (seed, reset count))"""

    imu: ImuConfig = field(default_factory=ImuConfig)
    encoders: EncoderConfig = field(default_factory=EncoderConfig)
    seed: int = 0


class G1Sensors:
    """The IMU and the encoders of one simulated G1, sampled when the executor publishes g1_debug."""

    def __init__(self, config: SensorConfig | None = None) -> None:
        self.config = config or SensorConfig()
        self.resets = 0  # sessions started so far: the next reset's noise stream is (seed, resets)
        self.reset()

    def reset(self) -> None:
        """A new session: the IMU is switched on again (new bias, new heading zero), readings restart."""
        rng = np.random.default_rng([int(self.config.seed), 7_919, self.resets])
        self.resets += 1
        self.imu = ImuModel(self.config.imu, rng)
        self.encoders = EncoderModel(self.config.encoders, rng)
        self._t_s: float | None = None
        self._last: tuple[ImuReading, np.ndarray, np.ndarray] | None = None

    def sample(self, t_s: float, R_world_pelvis: np.ndarray, omega_body_radps: np.ndarray, q_rad: np.ndarray,
               dq_radps: np.ndarray) -> tuple[ImuReading, np.ndarray, np.ndarray]:  # fmt: skip
        """(IMU reading, body_q, body_dq) at time ``t_s`` [s]; asked twice at one time it repeats the reading."""
        if self._last is not None and self._t_s is not None and t_s <= self._t_s:
            return self._last
        # The attitude filter runs at its own rate; a first sample integrates one 2 ms tick (SONIC's 500 Hz low level).
        dt = 0.002 if self._t_s is None else t_s - self._t_s
        reading = self.imu.measure(dt, R_world_pelvis, np.asarray(omega_body_radps, dtype=float))
        q, dq = self.encoders.measure(q_rad, dq_radps)
        self._t_s = t_s
        self._last = (reading, q, dq)
        return self._last
