"""The robot's pose as the pipeline knows it: T_world_pelvis and T_world_camera estimated from g1_debug samples.

The real G1 reports no position (SONIC's ``base_trans_measured`` is a constant and ``base_trans_target`` is its
planner's reference), so the pelvis pose comes from leg-kinematic odometry over the planted feet with the IMU's
attitude (pipeline.estimation.odometry.LegOdometry), and the head camera's pose from that pose at the frame's
exposure time (stamp + the camera-to-IMU offset) times the forward kinematics of the measured joints to the
camera mount. The same estimator runs on the robot (cyboracket_console's G1Backend) and in simulation
(SimBackend, sim.evaluation), fed only ``base_quat``, ``base_ang_vel``, ``body_q`` and ``body_dq``.

Start pose: the odometry is relative, so a session starts from a known spot (``RobotStateConfig.start_*``: the
robot is placed there, facing the net, before Start); the operator can re-anchor it there or elsewhere
(``re_anchor``). The first g1_debug sample after a (re-)anchor aligns the IMU's heading with the anchor's;
from then on nothing but g1_debug moves the estimate. The pelvis height comes from the leg kinematics over
the flat court, not from the anchor.
"""
from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from pipeline.estimation.odometry import LegOdometry, OdometryConfig, OdometryError
from pipeline.frames import make_transform, rot_z
from pipeline.kinematics.g1 import G1Kinematics
from pipeline.robot import NOMINAL_PELVIS_HEIGHT_M

log = logging.getLogger(__name__)

REQUIRED_FIELDS = ("base_quat", "base_ang_vel", "body_q", "body_dq")


class RobotStateError(ValueError):
    """Bad input to the robot-state estimator: a g1_debug sample lacking fields or malformed, a bad anchor."""


def _default_odometry() -> OdometryConfig:
    return OdometryConfig(camera_time_offset_s=-0.005)


@dataclass(frozen=True, kw_only=True)
class RobotStateConfig:
    """Robot-state estimation settings.

    odometry: the leg odometry's settings; its ``camera_time_offset_s`` (exposure = camera stamp + offset, on the
        IMU's clock [s]) defaults to -5 ms: a RealSense's frame timestamp marks the readout after the exposure,
        half of a 10 ms exposure after its middle (a calibrated figure on a real robot)
    start_x_m, start_y_m: the session's start spot in the court frame [m] (centre of our baseline)
    start_yaw_rad: heading at the start spot [rad] (0: facing the net along +x)
    max_gap_s: a gap between two g1_debug samples longer than this is logged: the odometry loses the foot
        contacts it spans [s]
    """

    odometry: OdometryConfig = field(default_factory=_default_odometry)
    start_x_m: float = 0.0
    start_y_m: float = 0.0
    start_yaw_rad: float = 0.0
    max_gap_s: float = 0.1

    def start_pose(self) -> np.ndarray:
        """T_world_pelvis (4, 4) of the start spot at the nominal standing height."""
        return make_transform(rot_z(self.start_yaw_rad), np.array([self.start_x_m, self.start_y_m, NOMINAL_PELVIS_HEIGHT_M]))


class RobotStateEstimate(NamedTuple):
    """One estimate.

    t_s: time of the g1_debug sample [s] (the caller's clock)
    T_world_pelvis: estimated pelvis pose (4, 4)
    q_joints: measured joints (29,) [rad] (body_q as reported)
    contacts: the feet taken as planted, e.g. ("left",)
    """

    t_s: float
    T_world_pelvis: np.ndarray
    q_joints: np.ndarray
    contacts: tuple[str, ...]


class RobotStateEstimator:
    """IMU + leg odometry of the pelvis and the head camera's pose, from g1_debug samples (module docstring)."""

    def __init__(self, kin: G1Kinematics, mount, config: RobotStateConfig | None = None) -> None:
        """mount: the head camera's mount, as G1Kinematics.T_pelvis_camera takes it (perception's CameraMount)."""
        self.config = config or RobotStateConfig()
        self.kin = kin
        self.mount = mount
        self._odometry = LegOdometry(kin, self.config.odometry)
        self.gaps = 0  # g1_debug gaps longer than max_gap_s
        self.reset()

    def reset(self) -> None:
        """Back to the configured start spot (a new session: the robot stands there)."""
        self.re_anchor(self.config.start_pose())

    def re_anchor(self, T_world_pelvis: np.ndarray) -> None:
        """Take ``T_world_pelvis`` (4, 4) as the pose at the next sample (the operator put the robot there)."""
        T = np.asarray(T_world_pelvis, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise RobotStateError(f"an anchor must be a finite (4, 4) transform, got shape {T.shape}")
        self._anchor = T.copy()
        self._latest: RobotStateEstimate | None = None

    @property
    def latest(self) -> RobotStateEstimate | None:
        """The newest estimate (None before the first sample after a reset)."""
        return self._latest

    def update(self, g1_debug: Mapping[str, Any], t_s: float) -> RobotStateEstimate:
        """Advance with one g1_debug sample taken at ``t_s`` [s]; a sample not newer than the last is ignored."""
        t_s = float(t_s)
        if not math.isfinite(t_s):
            raise RobotStateError(f"sample time must be finite, got {t_s}")
        missing = [k for k in REQUIRED_FIELDS if k not in g1_debug]
        if missing:
            raise RobotStateError(f"g1_debug sample lacks {', '.join(missing)}; needs {', '.join(REQUIRED_FIELDS)}")
        last = self._latest
        if last is not None and t_s <= last.t_s:
            return last
        try:
            if last is None:
                self._odometry.reset(self._anchor, np.asarray(g1_debug["base_quat"], dtype=float), t_s - 1e-6)
            elif t_s - last.t_s > self.config.max_gap_s:
                self.gaps += 1
                log.warning("g1_debug gap of %.3f s (%d so far): foot contacts in it are lost", t_s - last.t_s, self.gaps)
            est = self._odometry.update_from_g1_debug(g1_debug, t_s)
        except OdometryError as exc:
            raise RobotStateError(str(exc)) from exc
        q = np.asarray(g1_debug["body_q"], dtype=float).reshape(-1).copy()
        self._latest = RobotStateEstimate(t_s, est.T_world_pelvis, q, est.contacts)
        return self._latest

    def T_world_camera(self, t_camera_stamp_s: float) -> np.ndarray:
        """Head-camera pose (4, 4) at a camera frame's stamp [s] (same clock as the samples)."""
        if self._latest is None:
            raise RobotStateError("no g1_debug sample since the last reset: the camera pose is unknown")
        return self._odometry.T_world_camera(float(t_camera_stamp_s), self.mount)
