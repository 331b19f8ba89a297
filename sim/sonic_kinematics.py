"""The sonic executor's own kinematics of the G1: a Pinocchio model built from the simulator's MJCF, SONIC's VR points,
the executor's rest and seed postures, its waist and arm IK, and what the gait and the fall monitor need of a model.

The simulator models the robot and must not share the pipeline's assumptions (docs CONVENTIONS.md): the pipeline's
G1Kinematics, its IK and its postures (READY_ARM_POSTURE, CONTACT_ARM_POSTURE) are not used here. What the executor
shares with the pipeline is only what both read from the same sources: Unitree's MJCF (the model) and SONIC's VR
3-point definition (docs/SONIC_INTERFACE.md, from SONIC's deploy: ``left_wrist_yaw_link`` + (0.18, -0.025, 0),
``right_wrist_yaw_link`` + (0.18, 0.025, 0), ``torso_link`` + (0, 0, 0.35)).

Joint vectors are the simulator's 29 joints in MuJoCo order; poses are (4, 4) transforms in the pelvis frame unless a
world pelvis pose is given.
"""
from __future__ import annotations

import math

from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import NamedTuple

import numpy as np
import pinocchio as pin

try:  # the LAPACK gufunc np.linalg.solve calls (the same gesv) without its Python overhead
    from numpy.linalg._umath_linalg import solve1 as _solve
except ImportError:  # pragma: no cover - numpy without the private module
    _solve = np.linalg.solve

# SONIC's VR 3-point targets: (parent body, offset in its frame [m]) (SONIC's deploy; docs/SONIC_INTERFACE.md).
SONIC_VR_FRAMES: MappingProxyType[str, tuple[str, tuple[float, float, float]]] = MappingProxyType({
    "sonic_left_wrist": ("left_wrist_yaw_link", (0.18, -0.025, 0.0)),
    "sonic_right_wrist": ("right_wrist_yaw_link", (0.18, 0.025, 0.0)),
    "sonic_head": ("torso_link", (0.0, 0.0, 0.35)),
})  # fmt: skip

# The executor's rest posture with no VR target [rad]: elbows bent 0.9 / 0.5 rad, upper arms slightly forward and out,
# the racket arm forward-right. SONIC's policy holds a standing clip's arms; this posture stands in for it (the joint
# limits and the racket's clearance of the body are the only constraints, checked by FK in tests).
REST_POSTURE: MappingProxyType[str, float] = MappingProxyType({
    "left_shoulder_pitch_joint": 0.2, "left_shoulder_roll_joint": 0.25, "left_elbow_joint": 0.9,
    "right_shoulder_pitch_joint": -0.4, "right_shoulder_roll_joint": -0.5, "right_elbow_joint": 0.5,
})  # fmt: skip
# Second IK seed of the right arm, used where the warm start lands far from a target [rad]: upper arm forward and
# out, elbow half bent, forearm pronated, a generic reaching posture in the middle of the joint ranges (not a stroke
# pose).
REACH_SEED_POSTURE: MappingProxyType[str, float] = MappingProxyType({
    "right_shoulder_pitch_joint": -0.8, "right_shoulder_roll_joint": -0.3, "right_shoulder_yaw_joint": -0.5,
    "right_elbow_joint": 0.7, "right_wrist_yaw_joint": -1.0,
})  # fmt: skip


def _as_slice(index):
    """A slice for consecutive increasing integer indices (the same elements), else the index unchanged."""
    if isinstance(index, slice):
        return index
    idx = np.asarray(index).reshape(-1)
    if idx.dtype.kind in "iu" and len(idx) > 0 and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return index


class SimKinematicsError(ValueError):
    """A model without the G1's joints or frames, or bad joint vectors."""


@dataclass(frozen=True, kw_only=True)
class ArmIkSettings:
    """The executor's damped least-squares IK.

    max_iterations: iteration cap per call [-] (warm-started at 50 Hz: 12 reach a moving target)
    damping: Levenberg-Marquardt damping lambda (lambda^2 I) [-]
    rotation_weight: rotation error weight against position [m/rad]
    max_step_rad: largest joint change per iteration [rad]
    position_tolerance_m, rotation_tolerance_rad: convergence thresholds [m, rad]
    """

    max_iterations: int = 12
    damping: float = 0.05
    rotation_weight: float = 0.5
    max_step_rad: float = 0.4
    position_tolerance_m: float = 1e-3
    rotation_tolerance_rad: float = 1e-2


class ArmIkResult(NamedTuple):
    """q_joints (29,), position error [m], rotation error [rad]."""

    q_joints: np.ndarray
    position_error_m: float
    rotation_error_rad: float


class SimG1Kinematics:
    """Pinocchio model of the simulated G1 (floating base at the identity: pelvis-frame poses)."""

    def __init__(self, mjcf_path: str | Path, joint_names: tuple[str, ...]) -> None:
        path = Path(mjcf_path)
        if not path.is_file():
            raise SimKinematicsError(f"MJCF file not found: {path}")
        self.model = pin.buildModelFromMJCF(str(path))
        missing = [n for n in joint_names if not self.model.existJointName(n)]
        if missing or len(joint_names) != 29:
            raise SimKinematicsError(f"model {path} lacks joints {missing} (need the 29-DoF G1)")
        self.joint_names = tuple(joint_names)
        joints = [self.model.joints[self.model.getJointId(n)] for n in joint_names]
        self._idx_q = np.array([j.idx_q for j in joints])
        self._idx_v = np.array([j.idx_v for j in joints])
        self.q_lower = self.model.lowerPositionLimit[self._idx_q].copy()
        self.q_upper = self.model.upperPositionLimit[self._idx_q].copy()
        for name, (body, offset) in SONIC_VR_FRAMES.items():
            parent = self.model.frames[self.model.getFrameId(body)]
            placement = parent.placement * pin.SE3(np.eye(3), np.asarray(offset, dtype=float))
            self.model.addFrame(pin.Frame(name, parent.parentJoint, placement, pin.FrameType.OP_FRAME))
        self.data = self.model.createData()
        self._q0 = pin.neutral(self.model)

    # --- joint vectors ------------------------------------------------------------------------------
    def joint_index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise SimKinematicsError(f"unknown joint {name!r}") from None

    def q_from_named(self, values, q_base: np.ndarray | None = None) -> np.ndarray:
        q = np.zeros(29) if q_base is None else np.array(q_base, dtype=float, copy=True)
        for name, value in values.items():
            q[self.joint_index(name)] = value
        return q

    def ready_q(self) -> np.ndarray:
        """The executor's rest posture (REST_POSTURE; legs and waist at zero)."""
        return self.q_from_named(REST_POSTURE)

    def to_pinocchio_q(self, q_joints: np.ndarray) -> np.ndarray:
        q = np.asarray(q_joints, dtype=float)
        if q.shape != (29,) or not np.isfinite(q).all():
            raise SimKinematicsError(f"q_joints must be 29 finite values, got shape {q.shape}")
        out = self._q0.copy()
        out[self._idx_q] = q
        return out

    # --- poses and Jacobians ------------------------------------------------------------------------
    def forward(self, q_joints: np.ndarray, T_world_pelvis: np.ndarray | None = None,
                frames: tuple[str, ...] = ()) -> dict[str, np.ndarray]:  # fmt: skip
        """Poses (4, 4) of named frames, in the pelvis frame or, given T_world_pelvis, in the world."""
        pin.forwardKinematics(self.model, self.data, self.to_pinocchio_q(q_joints))
        out = {}
        for name in frames:
            if not self.model.existFrame(name):
                raise SimKinematicsError(f"unknown frame {name!r}")
            T = pin.updateFramePlacement(self.model, self.data, self.model.getFrameId(name)).homogeneous
            out[name] = T if T_world_pelvis is None else np.asarray(T_world_pelvis) @ T
        return out

    def frame_pose(self, q_joints: np.ndarray, frame: str) -> np.ndarray:
        return self.forward(q_joints, frames=(frame,))[frame]

    def _jacobian(self, q_pin: np.ndarray, frame_id: int) -> np.ndarray:
        pin.computeJointJacobians(self.model, self.data, q_pin)
        pin.updateFramePlacements(self.model, self.data)
        return pin.getFrameJacobian(self.model, self.data, frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)

    def frame_jacobian(self, q_joints: np.ndarray, frame: str) -> np.ndarray:
        """(6, 29) Jacobian of a frame, [linear; angular], pelvis axes."""
        return self._jacobian(self.to_pinocchio_q(q_joints), self.model.getFrameId(frame))[:, self._idx_v]

    # --- IK -----------------------------------------------------------------------------------------
    def solve_dls(self, frame: str, T_pelvis_target: np.ndarray, q_init: np.ndarray, joints: np.ndarray,
                  settings: ArmIkSettings) -> ArmIkResult:  # fmt: skip
        """Damped least squares of ``joints`` (indices in the 29-vector) moving ``frame`` to a pelvis-frame target;
        the best iterate is returned, every iterate clipped to the joint limits."""
        fid = self.model.getFrameId(frame)
        q = np.clip(np.asarray(q_init, dtype=float), self.q_lower, self.q_upper)
        w = np.array([1.0, 1.0, 1.0] + [settings.rotation_weight] * 3)
        w_rows = w[:, None]
        damping = settings.damping**2 * np.eye(6)
        joints = _as_slice(joints)  # the arm and waist chains are consecutive: basic slices instead of fancy indexing
        cols = _as_slice(self._idx_v[joints])
        lo, hi = self.q_lower[joints], self.q_upper[joints]
        q_pin = self.to_pinocchio_q(q)  # validated once; then only ``joints`` change, written in place
        iq = _as_slice(self._idx_q[joints])
        model, data, lwa = self.model, self.data, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        best = None
        for it in range(settings.max_iterations + 1):
            pin.computeJointJacobians(model, data, q_pin)
            cur = pin.updateFramePlacement(model, data, fid)  # the one frame this IK reads
            J = pin.getFrameJacobian(model, data, fid, lwa)
            e_pos = T_pelvis_target[:3, 3] - cur.translation
            e_rot = pin.log3(T_pelvis_target[:3, :3].dot(cur.rotation.T))
            pe, re = math.sqrt(e_pos.dot(e_pos)), math.sqrt(e_rot.dot(e_rot))  # np.linalg.norm's arithmetic
            cost = pe + settings.rotation_weight * re
            if best is None or cost < best[0]:
                best = (cost, q.copy(), pe, re)
            if (pe < settings.position_tolerance_m and re < settings.rotation_tolerance_rad) or it == settings.max_iterations:
                break
            A = w_rows * J[:, cols]
            dq = A.T.dot(_solve(A.dot(A.T) + damping, w * np.concatenate([e_pos, e_rot])))
            step = max(map(abs, dq.tolist()))
            if step > settings.max_step_rad:
                dq *= settings.max_step_rad / step
            q_joints = np.minimum(np.maximum(q[joints] + dq, lo), hi)
            if not np.isfinite(q_joints).all():
                raise SimKinematicsError(f"IK of {frame!r} diverged to non-finite joints")
            q[joints] = q_joints
            q_pin[iq] = q_joints
        _, q_best, pe, re = best
        return ArmIkResult(q_best, pe, re)
