"""Pelvis and head-camera pose in the world from what the G1 reports: IMU orientation plus leg odometry.

Only ``g1_debug`` fields are used (``base_quat``, ``base_ang_vel``, ``body_q``, ``body_dq``; SONIC's map has
no position: ``base_trans_measured`` is a constant and ``base_trans_target`` is the planner's reference).

- Orientation: the IMU's quaternion, turned so that its yaw zero matches the heading given at ``reset``.
- Position: a planted foot does not move, so while a foot is in contact the pelvis sits at that foot's
  world anchor minus the leg vector R_world_pelvis p_pelvis_foot (forward kinematics of the measured
  joints). A foot enters contact when it is (within ``contact_height_m``) the lowest and its world velocity
  implied by the joint rates and the gyro agrees with the other contact's; its anchor is set from the
  current estimate then, so the estimate never jumps. Drift comes only from the IMU's heading error and
  from the brief slip of a foot around touchdown and lift-off. The court is flat: an anchor's height is the
  floor's (``ground_height_m``), so the pelvis and camera heights come from the leg kinematics, not from the
  start pose, and do not drift.
- Camera: T_world_pelvis at the camera's exposure time (timestamp plus the camera-to-IMU offset),
  interpolated between IMU ticks, times the FK of the measured joints to the camera mount.
"""
from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from pipeline.frames import make_transform, quat_wxyz_to_matrix, rot_z, so3_exp, so3_log, yaw_of_matrix
from pipeline.kinematics.g1 import G1Kinematics

SIDES = ("left", "right")


class OdometryError(ValueError):
    """Bad input to the odometry: missing or malformed g1_debug fields, time going backwards, no reset."""


@dataclass(frozen=True, kw_only=True)
class OdometryConfig:
    """Leg-odometry settings.

    p_ankle_contact_m: the foot's contact point in its ankle-roll frame [m] (sole centre of Unitree's G1:
        between the heel and toe contact spheres, 0.035 below the ankle)
    contact_height_m: a foot this close (in world z) to the lowest foot may be in contact [m]
    enter_speed_mps: a foot enters contact when its implied pelvis velocity is this close to the lowest
        foot's [m/s]
    leave_speed_mps: and leaves it when they differ by more than this (hysteresis) [m/s]
    camera_time_offset_s: t_exposure = t_camera_stamp + this, on the IMU's clock [s] (a calibrated figure:
        the RealSense's stamp vs the exposure's middle, plus the clock offset to the robot)
    history_s: how much pose history the camera lookup keeps [s]
    ground_height_m: height of the flat floor the feet stand on [m] (a tennis court: 0 in the court frame);
        None: anchors keep the height of the estimate (uneven ground)
    """

    p_ankle_contact_m: tuple[float, float, float] = (0.035, 0.0, -0.035)
    contact_height_m: float = 0.015
    enter_speed_mps: float = 0.05
    leave_speed_mps: float = 0.12
    camera_time_offset_s: float = 0.0
    history_s: float = 0.5
    ground_height_m: float | None = 0.0


class OdometryEstimate(NamedTuple):
    """One odometry update.

    t_s: IMU time of the sample [s]
    T_world_pelvis: estimated pelvis pose (4, 4)
    contacts: which feet are taken as planted, e.g. ("left",)
    """

    t_s: float
    T_world_pelvis: np.ndarray
    contacts: tuple[str, ...]


class _Sample(NamedTuple):
    t_s: float
    R: np.ndarray
    p: np.ndarray
    q: np.ndarray
    omega: np.ndarray
    dq: np.ndarray


class LegOdometry:
    """IMU + leg-kinematic odometry of the pelvis, and the head camera's pose from it (see module docstring)."""

    def __init__(self, kin: G1Kinematics, config: OdometryConfig | None = None) -> None:
        self.config = config or OdometryConfig()
        self.kin = kin
        self._frames = {s: f"{s}_ankle_roll_link" for s in SIDES}
        self._p_contact = np.asarray(self.config.p_ankle_contact_m, dtype=float)
        self._R_align: np.ndarray | None = None

    def reset(self, T_world_pelvis: np.ndarray, base_quat_wxyz: np.ndarray, t_s: float = 0.0) -> None:
        """Start from a known pelvis pose (the robot's place on the court) and the IMU's quaternion there."""
        T = np.asarray(T_world_pelvis, dtype=float)
        R_imu = quat_wxyz_to_matrix(np.asarray(base_quat_wxyz, dtype=float))
        self._R_align = rot_z(yaw_of_matrix(T[:3, :3]) - yaw_of_matrix(R_imu))
        self._p = T[:3, 3].copy()
        self._v = np.zeros(3)  # recent pelvis velocity [m/s], world
        self._anchors: dict[str, np.ndarray | None] = {s: None for s in SIDES}
        self._t: float | None = None
        self._history: deque[_Sample] = deque()

    # --- updates ----------------------------------------------------------------------------------
    def update_from_g1_debug(self, state: Mapping[str, Any], t_s: float) -> OdometryEstimate:
        """One update from a decoded g1_debug map (the keys SONIC publishes)."""
        try:
            return self.update(t_s, state["base_quat"], state["base_ang_vel"], state["body_q"], state["body_dq"])
        except KeyError as exc:
            raise OdometryError(f"g1_debug map lacks {exc.args[0]!r}; needs base_quat, base_ang_vel, body_q, body_dq") from None

    def update(self, t_s: float, base_quat: np.ndarray, base_ang_vel: np.ndarray, body_q: np.ndarray,
               body_dq: np.ndarray) -> OdometryEstimate:  # fmt: skip
        """Advance with one IMU + joint-encoder sample at time ``t_s`` [s] (IMU clock)."""
        if self._R_align is None:
            raise OdometryError("call reset(T_world_pelvis, base_quat) before update")
        if self._t is not None and t_s <= self._t:
            raise OdometryError(f"time must increase: {t_s} after {self._t}")
        q = self._vector(body_q, 29, "body_q")
        dq = self._vector(body_dq, 29, "body_dq")
        omega = self._vector(base_ang_vel, 3, "base_ang_vel")
        R = self._R_align @ quat_wxyz_to_matrix(self._vector(base_quat, 4, "base_quat"))
        legs, implied_v = {}, {}
        for side in SIDES:
            frame = self._frames[side]
            T_pf = self.kin.frame_pose(q, frame)
            r = T_pf[:3, :3] @ self._p_contact  # ankle origin to contact point, pelvis axes
            p_pf = T_pf[:3, 3] + r
            J = self.kin.frame_jacobian(q, frame)  # (6, 29) [linear; angular], pelvis axes
            v_rel = J[:3] @ dq + np.cross(J[3:] @ dq, r)
            legs[side] = p_pf
            # If this foot is planted, the pelvis moves at minus the foot's velocity seen from the pelvis.
            implied_v[side] = -R @ (np.cross(omega, p_pf) + v_rel)
        heights = {s: float((R @ legs[s])[2]) for s in SIDES}
        floor = min(heights.values())
        near = {s: heights[s] - floor < self.config.contact_height_m for s in SIDES}
        # The reference foot: of the feet near the ground, the one whose implied pelvis velocity best matches
        # the pelvis's recent velocity (a lifting or landing foot still moves; height alone cannot tell
        # when the IMU's tilt error makes a planted foot look a few mm higher than a lifting one).
        reference = min((s for s in SIDES if near[s]), key=lambda s: float(np.linalg.norm(implied_v[s] - self._v)))
        contacts = []
        for side in SIDES:
            if side == reference:
                contacts.append(side)
                continue
            dv = float(np.linalg.norm(implied_v[side] - implied_v[reference]))
            was = self._anchors[side] is not None
            if near[side] and dv < (self.config.leave_speed_mps if was else self.config.enter_speed_mps):
                contacts.append(side)
        # Position from the feet already anchored; feet new to contact are anchored on that estimate.
        anchored = [s for s in contacts if self._anchors[s] is not None]
        if not anchored:
            # The support changed between two samples (touchdown and lift-off inside one 20 ms tick): the
            # foot that was planted until a moment ago is the best reference for this sample.
            anchored = [s for s in SIDES if self._anchors[s] is not None]
        if anchored:
            p_new = np.mean([self._anchors[s] - R @ legs[s] for s in anchored], axis=0)
            if self._t is not None:
                self._v = implied_v[reference] if t_s - self._t <= 0.0 else 0.5 * (self._v + (p_new - self._p) / (t_s - self._t))
            self._p = p_new
        for side in SIDES:
            if side not in contacts:
                self._anchors[side] = None
            elif self._anchors[side] is None:
                anchor = self._p + R @ legs[side]
                if self.config.ground_height_m is not None:
                    anchor[2] = self.config.ground_height_m
                self._anchors[side] = anchor
        self._t = t_s
        self._history.append(_Sample(t_s, R, self._p.copy(), q.copy(), omega.copy(), dq.copy()))
        while self._history and self._history[0].t_s < t_s - self.config.history_s:
            self._history.popleft()
        return OdometryEstimate(t_s, make_transform(R, self._p.copy()), tuple(contacts))

    # --- camera -----------------------------------------------------------------------------------
    def T_world_pelvis_at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Pelvis pose (4, 4) and joints (29,) at time ``t_s`` [s] on the IMU clock: interpolated between the
        two samples around it, or extrapolated with the gyro and joint rates up to 50 ms past the last."""
        if not self._history:
            raise OdometryError("no odometry sample yet")
        hist = self._history
        if t_s >= hist[-1].t_s:
            s = hist[-1]
            h = min(t_s - s.t_s, 0.05)
            R = s.R @ so3_exp(s.omega * h)
            return make_transform(R, s.p), s.q + s.dq * h
        if t_s <= hist[0].t_s:
            s = hist[0]
            return make_transform(s.R, s.p), s.q
        k = next(i for i in range(len(hist) - 1, -1, -1) if hist[i].t_s <= t_s)
        a, b = hist[k], hist[k + 1]
        u = (t_s - a.t_s) / (b.t_s - a.t_s)
        R = a.R @ so3_exp(u * so3_log(a.R.T @ b.R))
        return make_transform(R, a.p + u * (b.p - a.p)), a.q + u * (b.q - a.q)

    def T_world_camera(self, t_camera_stamp_s: float, mount) -> np.ndarray:
        """Head-camera pose (4, 4) at a camera frame's timestamp; ``mount`` as in G1Kinematics.T_pelvis_camera."""
        T_world_pelvis, q = self.T_world_pelvis_at(t_camera_stamp_s + self.config.camera_time_offset_s)
        return T_world_pelvis @ self.kin.T_pelvis_camera(q, mount)

    @staticmethod
    def _vector(value, size: int, name: str) -> np.ndarray:
        arr = np.asarray(value, dtype=float).reshape(-1)
        if arr.size != size or not np.all(np.isfinite(arr)):
            raise OdometryError(f"{name} must be {size} finite values, got {arr.size}")
        return arr
