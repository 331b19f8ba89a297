"""Drives the gait, feasibility and IMU modules from a pelvis reference trajectory (tests and benchmarks).

The reference here is a plain rate-limited integrator of planar velocity and heading commands, not SONIC's
base response (sim/sonic_executor.py models that); its limits default to the envelope of issue 15:
Unitree's 2.0 m/s for the G1, 2.5 m/s^2 forward and 1.5 m/s^2 sideways and backwards.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from pipeline.estimation.odometry import LegOdometry, OdometryConfig
from pipeline.frames import rot_z, so3_log, wrap_angle
from pipeline.kinematics.g1 import G1Kinematics
from pipeline.perception.geometry import CameraMount
from sim.gait import BaseReference, GaitGenerator, GaitState
from sim.imu import ImuConfig, ImuModel


@dataclass(frozen=True, kw_only=True)
class ReferenceLimits:
    """Envelope of the reference integrator.

    max_speed_mps: planar speed cap forwards [m/s] (Unitree: about 2 m/s for the G1)
    max_backward_speed_mps, max_side_speed_mps: caps backwards and sideways [m/s]; the velocity is kept inside
        the ellipse of these semi-axes (sim/gait.py side-steps widen the stance by at most 0.3 m per step of about 0.37 s: 0.4 m/s)
    max_accel_forward_mps2: forward acceleration limit [m/s^2] (issue 15's default 2.5)
    max_accel_side_mps2: sideways and backwards acceleration limit [m/s^2] (issue 15's default 1.5)
    max_yaw_rate_radps: heading rate limit [rad/s]
    max_yaw_accel_radps2: heading acceleration limit [rad/s^2]
    yaw_gain_per_s: heading error to heading rate gain [1/s]
    height_m: pelvis height [m] (SONIC's default 0.78874)
    """

    max_speed_mps: float = 2.0
    max_backward_speed_mps: float = 1.0
    max_side_speed_mps: float = 0.5
    max_accel_forward_mps2: float = 2.5
    max_accel_side_mps2: float = 1.5
    max_yaw_rate_radps: float = 1.5
    max_yaw_accel_radps2: float = 6.0
    yaw_gain_per_s: float = 4.0
    height_m: float = 0.78874


class BaseReferenceIntegrator:
    """Integrates velocity and heading commands into a smooth, limited BaseReference."""

    def __init__(self, limits: ReferenceLimits | None = None, p_world_xy=(0.0, 0.0), yaw_rad: float = 0.0) -> None:
        self.limits = limits or ReferenceLimits()
        self.p = np.asarray(p_world_xy, dtype=float).copy()
        self.v = np.zeros(2)
        self.yaw = float(yaw_rad)
        self.yaw_rate = 0.0

    def reference(self) -> BaseReference:
        return BaseReference(p_world_xy=self.p.copy(), yaw_rad=self.yaw, height_m=self.limits.height_m,
                             v_world_xy=self.v.copy(), yaw_rate_radps=self.yaw_rate)  # fmt: skip

    def step(self, dt: float, v_cmd_world_xy, yaw_cmd_rad: float | None = None) -> BaseReference:
        """Advance by ``dt`` [s] towards a planar velocity [m/s] and a heading [rad] (None: keep)."""
        lim = self.limits
        R = rot_z(self.yaw)[:2, :2]
        v_cmd_base = R.T @ np.asarray(v_cmd_world_xy, dtype=float)
        a_x = lim.max_speed_mps if v_cmd_base[0] >= 0 else lim.max_backward_speed_mps
        scale = math.hypot(v_cmd_base[0] / a_x, v_cmd_base[1] / lim.max_side_speed_mps)
        v_cmd = R @ (v_cmd_base / max(scale, 1.0))
        dv_base = R.T @ (v_cmd - self.v)
        # Forward acceleration up to the forward limit; braking and backward acceleration up to the side limit.
        dv_base[0] = float(np.clip(dv_base[0], -lim.max_accel_side_mps2 * dt, lim.max_accel_forward_mps2 * dt))
        dv_base[1] = float(np.clip(dv_base[1], -lim.max_accel_side_mps2 * dt, lim.max_accel_side_mps2 * dt))
        v_new = self.v + R @ dv_base
        self.p = self.p + 0.5 * (self.v + v_new) * dt
        self.v = v_new
        rate_cmd = 0.0 if yaw_cmd_rad is None else lim.yaw_gain_per_s * wrap_angle(yaw_cmd_rad - self.yaw)
        rate_cmd = float(np.clip(rate_cmd, -lim.max_yaw_rate_radps, lim.max_yaw_rate_radps))
        d_rate = float(np.clip(rate_cmd - self.yaw_rate, -lim.max_yaw_accel_radps2 * dt, lim.max_yaw_accel_radps2 * dt))
        new_rate = self.yaw_rate + d_rate
        self.yaw = wrap_angle(self.yaw + 0.5 * (self.yaw_rate + new_rate) * dt)
        self.yaw_rate = new_rate
        return self.reference()


class WalkSample(NamedTuple):
    """One step of a harness run: the reference and the gait's output."""

    ref: BaseReference
    gait: GaitState


def walk(gait: GaitGenerator, commands, duration_s: float, dt: float = 0.002,
         integrator: BaseReferenceIntegrator | None = None) -> list[WalkSample]:  # fmt: skip
    """Run the gait for ``duration_s`` [s]; ``commands(t) -> (v_cmd_world_xy, yaw_cmd_rad or None)``."""
    integ = integrator or BaseReferenceIntegrator()
    gait.reset(integ.reference(), 0.0)
    out = []
    n = int(round(duration_s / dt))
    for k in range(1, n + 1):
        t = k * dt
        v_cmd, yaw_cmd = commands(t)
        ref = integ.step(dt, v_cmd, yaw_cmd)
        out.append(WalkSample(ref, gait.update(t, ref)))
    return out


def random_commands(rng: np.random.Generator, duration_s: float, *, max_speed_mps: float = 2.0,
                    hold_s: tuple[float, float] = (0.5, 2.0)):  # fmt: skip
    """A piecewise-constant random command sequence: planar velocities and headings held 0.5-2 s each."""
    times, cmds = [0.0], []
    t = 0.0
    while t < duration_s:
        speed = rng.uniform(0.0, max_speed_mps) if rng.random() > 0.2 else 0.0
        direction = rng.uniform(-math.pi, math.pi)
        cmds.append((speed * np.array([math.cos(direction), math.sin(direction)]), rng.uniform(-math.pi, math.pi)))
        t += rng.uniform(*hold_s)
        times.append(t)

    def commands(t_s: float):
        i = min(int(np.searchsorted(times, t_s, side="right")) - 1, len(cmds) - 1)
        return cmds[i]

    return commands


def default_gait(g1_path) -> GaitGenerator:
    """A gait generator on the G1 model at ``g1_path`` (an MJCF)."""
    return GaitGenerator(G1Kinematics.from_mjcf(g1_path))


def rally_commands(t: float):
    """10 s of tennis footwork facing the net: shuffles left and right, a step in and back, a short sprint."""
    phases = [(1.2, (0.0, 0.4)), (1.2, (0.0, -0.4)), (1.0, (0.8, 0.0)), (1.0, (-0.6, 0.0)),
              (1.2, (0.0, -0.4)), (1.0, (1.5, 0.0)), (1.0, (-0.8, 0.2)), (2.4, (0.0, 0.0))]  # fmt: skip
    t_end = 0.0
    for duration, v in phases:
        t_end += duration
        if t < t_end:
            return np.array(v), 0.0
    return np.zeros(2), 0.0


class OdometryRun(NamedTuple):
    """Result of ``odometry_run``.

    drift_m: horizontal pelvis position error at the end [m]
    distance_m: path length of the base reference [m]
    camera_errors_deg: head-camera orientation error of each frame [deg]
    imu_error_max_deg: largest attitude error of the IMU itself after the yaw alignment [deg]
    """

    drift_m: float
    distance_m: float
    camera_errors_deg: np.ndarray
    imu_error_max_deg: float


def odometry_run(kin: G1Kinematics, commands, duration_s: float, seed: int, *, dt_s: float = 0.004,
                 debug_every: int = 5, camera_every: int = 8, camera_offset_s: float = 0.012,
                 camera_offset_known: bool = True, imu_config: ImuConfig | None = None) -> OdometryRun:  # fmt: skip
    """Walk with the gait (the truth; waist and right arm moving as in a rally), measure with the IMU model,
    estimate with the leg odometry from g1_debug-like samples every ``debug_every`` gait steps (50 Hz at the
    defaults), and look up the head camera at exposures every ``camera_every`` steps, stamped
    ``camera_offset_s`` before the exposure."""
    gait = GaitGenerator(kin)
    samples = walk(gait, commands, duration_s, dt=dt_s)
    rng = np.random.default_rng(seed)
    imu = ImuModel(imu_config or ImuConfig(), rng)
    iw = kin.joint_index("waist_yaw_joint")
    isp = kin.joint_index("right_shoulder_pitch_joint")
    q_ready = kin.ready_q()
    qs = []
    for k, s in enumerate(samples):  # the upper body moves too: waist and arm, as in a rally
        q = gait.apply_legs(q_ready, s.gait.q_legs)
        q[iw] = 0.3 * math.sin(2 * math.pi * 0.8 * k * dt_s)
        q[isp] = -0.4 + 0.3 * math.sin(2 * math.pi * 1.3 * k * dt_s)
        qs.append(q)
    qs = np.array(qs)
    dqs = np.gradient(qs, dt_s, axis=0)
    T_true = [s.gait.T_world_pelvis for s in samples]
    odo = LegOdometry(kin, OdometryConfig(camera_time_offset_s=camera_offset_s if camera_offset_known else 0.0))
    first = imu.measure(dt_s, T_true[0][:3, :3], np.zeros(3))
    odo.reset(T_true[0], first.base_quat, 0.0)
    mount = CameraMount()
    cam_errors, pending, imu_errors = [], [], []
    R_prev = T_true[0][:3, :3]
    for k in range(1, len(samples)):
        R = T_true[k][:3, :3]
        omega = so3_log(R_prev.T @ R) / dt_s
        R_prev = R
        reading = imu.measure(dt_s, R, omega)
        t = k * dt_s
        if k % camera_every == 0:
            pending.append((t - camera_offset_s, T_true[k] @ kin.T_pelvis_camera(qs[k], mount)))
        if k % debug_every == 0:
            state = {"base_quat": reading.base_quat, "base_ang_vel": reading.base_ang_vel,
                     "body_q": qs[k], "body_dq": dqs[k]}  # fmt: skip
            est = odo.update_from_g1_debug(state, t)
            imu_errors.append(math.degrees(np.linalg.norm(so3_log(est.T_world_pelvis[:3, :3].T @ R))))
            # Frames are looked up once the IMU sample after their exposure has arrived.
            while pending and pending[0][0] + camera_offset_s <= t:
                stamp, T_cam_true = pending.pop(0)
                T_cam = odo.T_world_camera(stamp, mount)
                cam_errors.append(math.degrees(np.linalg.norm(so3_log(T_cam[:3, :3].T @ T_cam_true[:3, :3]))))
    T_est, _ = odo.T_world_pelvis_at(samples[-1].gait.t_s)
    drift = float(np.linalg.norm(T_est[:2, 3] - T_true[-1][:2, 3]))
    path = np.array([s.ref.p_world_xy for s in samples])
    distance = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    return OdometryRun(drift, distance, np.array(cam_errors), max(imu_errors))
