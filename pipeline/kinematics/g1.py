"""G1 kinematics with Pinocchio: joint ordering, body and SONIC VR point poses, camera pose, Jacobians, arm IK.

All poses are (4, 4) homogeneous transforms. ``T_pelvis_x`` maps frame x into the pelvis (SONIC's
root) frame; ``forward`` also gives ``T_world_x`` when the pelvis pose is known. Joint vectors
``q_joints`` are 29 values in MuJoCo order (the order of ``G1_JOINT_NAMES``, of SONIC's ``body_q``
and of Unitree's MJCF), in radians.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Literal, NamedTuple

import numpy as np
import pinocchio as pin

from pipeline.robot import SONIC_HEAD_OFFSET_M, SONIC_LEFT_WRIST_OFFSET_M, SONIC_RIGHT_WRIST_OFFSET_M

Side = Literal["left", "right"]

G1_JOINT_NAMES: tuple[str, ...] = (
    "left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint", "left_knee_joint",
    "left_ankle_pitch_joint", "left_ankle_roll_joint",
    "right_hip_pitch_joint", "right_hip_roll_joint", "right_hip_yaw_joint", "right_knee_joint",
    "right_ankle_pitch_joint", "right_ankle_roll_joint",
    "waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint",
    "left_shoulder_pitch_joint", "left_shoulder_roll_joint", "left_shoulder_yaw_joint", "left_elbow_joint",
    "left_wrist_roll_joint", "left_wrist_pitch_joint", "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint", "right_shoulder_roll_joint", "right_shoulder_yaw_joint", "right_elbow_joint",
    "right_wrist_roll_joint", "right_wrist_pitch_joint", "right_wrist_yaw_joint",
)  # fmt: skip
NUM_JOINTS = len(G1_JOINT_NAMES)
WAIST_JOINT_NAMES: tuple[str, ...] = ("waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint")
_ARM_JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll", "wrist_pitch", "wrist_yaw")

# SONIC's VR 3-point targets: (parent body, offset in the body frame [m]).
SONIC_VR_POINTS: MappingProxyType[str, tuple[str, tuple[float, float, float]]] = MappingProxyType(
    {
        "sonic_left_wrist": ("left_wrist_yaw_link", SONIC_LEFT_WRIST_OFFSET_M),
        "sonic_right_wrist": ("right_wrist_yaw_link", SONIC_RIGHT_WRIST_OFFSET_M),
        "sonic_head": ("torso_link", SONIC_HEAD_OFFSET_M),
    }
)

# Ready stance [rad]: left arm relaxed in front of the body, right arm forward-right with the
# forearm near horizontal, as when holding a racket out in front (checked in tests/test_kinematics.py).
READY_ARM_POSTURE: MappingProxyType[str, float] = MappingProxyType(
    {
        "left_shoulder_pitch_joint": 0.2,
        "left_shoulder_roll_joint": 0.25,
        "left_shoulder_yaw_joint": 0.0,
        "left_elbow_joint": 0.9,
        "left_wrist_roll_joint": 0.0,
        "left_wrist_pitch_joint": 0.0,
        "left_wrist_yaw_joint": 0.0,
        "right_shoulder_pitch_joint": -0.4,
        "right_shoulder_roll_joint": -0.5,
        "right_shoulder_yaw_joint": 0.0,
        "right_elbow_joint": 0.5,
        "right_wrist_roll_joint": 0.0,
        "right_wrist_pitch_joint": 0.0,
        "right_wrist_yaw_joint": 0.0,
    }
)


def arm_joint_names(side: Side) -> tuple[str, ...]:
    """The 7 arm joints of one side, shoulder to wrist."""
    if side not in ("left", "right"):
        raise KinematicsError(f"side must be 'left' or 'right', got {side!r}")
    return tuple(f"{side}_{name}_joint" for name in _ARM_JOINTS)


class KinematicsError(ValueError):
    """Bad input to the kinematics: wrong shape, unknown frame or joint, unusable model."""


class SonicVrPoints(NamedTuple):
    """SONIC's three VR targets as (4, 4) poses in the pelvis frame."""

    T_pelvis_left_wrist: np.ndarray
    T_pelvis_right_wrist: np.ndarray
    T_pelvis_head: np.ndarray


class IkResult(NamedTuple):
    """Result of ``solve_arm_ik``.

    q_joints: solution (29,), MuJoCo order [rad], within the joint limits
    position_error_m: remaining distance between frame and target [m]
    rotation_error_rad: remaining rotation angle between frame and target [rad]
    iterations: iterations used
    converged: both errors below the tolerances
    """

    q_joints: np.ndarray
    position_error_m: float
    rotation_error_rad: float
    iterations: int
    converged: bool


@dataclass(frozen=True, kw_only=True)
class IkConfig:
    """Damped least-squares IK settings.

    max_iterations: iteration cap [-]
    damping: Levenberg-Marquardt damping lambda added as lambda^2 I [-]
    position_tolerance_m: convergence threshold on the position error [m]
    rotation_tolerance_rad: convergence threshold on the rotation error [rad]
    rotation_weight: weight of the rotation error against position (0 = position only) [m/rad]
    max_step_rad: largest joint change per iteration [rad]
    """

    max_iterations: int = 100
    damping: float = 0.05
    position_tolerance_m: float = 1e-3
    rotation_tolerance_rad: float = 1e-2
    rotation_weight: float = 0.3
    max_step_rad: float = 0.3


class G1Kinematics:
    """Pinocchio model of the G1 with its free-flyer root fixed at the identity (the pelvis frame).

    The constructor adds the three SONIC VR points to ``model`` as operational frames
    (``sonic_left_wrist``, ``sonic_right_wrist``, ``sonic_head``). Not thread-safe: one instance
    owns one ``pin.Data``; give each thread its own instance.
    """

    def __init__(self, model: pin.Model) -> None:
        missing = [n for n in G1_JOINT_NAMES if not model.existJointName(n)]
        if missing:
            raise KinematicsError(f"model lacks G1 joints {missing}; expected the 29-DoF G1")
        self.model = model
        joints = [model.joints[model.getJointId(n)] for n in G1_JOINT_NAMES]
        self._idx_q = np.array([j.idx_q for j in joints])  # (29,) positions in Pinocchio q
        self._idx_v = np.array([j.idx_v for j in joints])  # (29,) columns of Pinocchio Jacobians
        self.joint_names = G1_JOINT_NAMES
        self.q_lower = model.lowerPositionLimit[self._idx_q].copy()  # (29,) [rad]
        self.q_upper = model.upperPositionLimit[self._idx_q].copy()  # (29,) [rad]
        self._q_base = pin.neutral(model)
        for name, (body, offset) in SONIC_VR_POINTS.items():
            if not model.existFrame(name):
                parent = model.frames[self._frame_id(body)]
                placement = parent.placement * pin.SE3(np.eye(3), np.asarray(offset))
                model.addFrame(pin.Frame(name, parent.parentJoint, placement, pin.FrameType.OP_FRAME))
        self.data = model.createData()
        self.body_names: tuple[str, ...] = tuple(f.name for f in model.frames if f.type == pin.FrameType.BODY)
        self._pelvis_id = self._frame_id("pelvis")
        pin.framesForwardKinematics(model, self.data, self._q_base)
        if not self.data.oMf[self._pelvis_id].isIdentity(1e-9):
            raise KinematicsError("the pelvis frame must coincide with the free-flyer root at the neutral base pose")

    @classmethod
    def from_mjcf(cls, path: str | Path) -> G1Kinematics:
        """Build from an MJCF file (Unitree's, mjlab's or the embedded G1) with ``pin.buildModelFromMJCF``."""
        path = Path(path)
        if not path.is_file():
            raise KinematicsError(f"MJCF file not found: {path}")
        model = pin.buildModelFromMJCF(str(path))
        if model.nq != 36 or model.nv != 35:
            raise KinematicsError(f"{path} gives nq={model.nq}, nv={model.nv}; the floating-base G1 has 36 and 35")
        return cls(model)

    # --- joint vectors -------------------------------------------------------------------------------
    def joint_index(self, name: str) -> int:
        """Index of a joint in the 29-vector (MuJoCo order)."""
        try:
            return G1_JOINT_NAMES.index(name)
        except ValueError:
            raise KinematicsError(f"unknown joint {name!r}; valid joints: {', '.join(G1_JOINT_NAMES)}") from None

    def q_from_named(self, values: dict[str, float] | MappingProxyType, q_base: np.ndarray | None = None) -> np.ndarray:
        """A 29-vector from named joint values; unnamed joints keep ``q_base`` (default zeros)."""
        q = np.zeros(NUM_JOINTS) if q_base is None else self._check_q(q_base).copy()
        for name, value in values.items():
            q[self.joint_index(name)] = value
        return q

    def ready_q(self) -> np.ndarray:
        """The 29-vector of ``READY_ARM_POSTURE`` with legs and waist at zero."""
        return self.q_from_named(READY_ARM_POSTURE)

    def to_pinocchio_q(self, q_joints: np.ndarray) -> np.ndarray:
        """Pinocchio configuration (nq,) with the base at the identity and the 29 joints placed."""
        q = self._q_base.copy()
        q[self._idx_q] = self._check_q(q_joints)
        return q

    def from_pinocchio_q(self, q_pin: np.ndarray) -> np.ndarray:
        """The 29 joint values (MuJoCo order) of a Pinocchio configuration."""
        return np.asarray(q_pin, dtype=float)[self._idx_q].copy()

    def clamp(self, q_joints: np.ndarray) -> np.ndarray:
        """Joint vector clipped to the model's limits."""
        return np.clip(self._check_q(q_joints), self.q_lower, self.q_upper)

    # --- poses ---------------------------------------------------------------------------------------
    def forward(
        self,
        q_joints: np.ndarray,
        T_world_pelvis: np.ndarray | None = None,
        frames: tuple[str, ...] | None = None,
    ) -> dict[str, np.ndarray]:
        """Poses (4, 4) of named frames: every body and SONIC VR point unless ``frames`` is given.

        They are ``T_pelvis_<frame>`` when ``T_world_pelvis`` is None, ``T_world_<frame>`` otherwise.
        """
        names = frames if frames is not None else self.body_names + tuple(SONIC_VR_POINTS)
        frame_ids = [self._frame_id(name) for name in names]
        pin.forwardKinematics(self.model, self.data, self.to_pinocchio_q(q_joints))
        # The free-flyer root is at the identity and coincides with the pelvis (checked in __init__),
        # so Pinocchio's world placements are pelvis-frame poses.
        T_pelvis = [pin.updateFramePlacement(self.model, self.data, fid).homogeneous for fid in frame_ids]
        if T_world_pelvis is not None:
            T_world_pelvis = _check_transform(T_world_pelvis)
            T_pelvis = [T_world_pelvis @ T for T in T_pelvis]
        return dict(zip(names, T_pelvis))

    def frame_pose(self, q_joints: np.ndarray, frame: str) -> np.ndarray:
        """``T_pelvis_<frame>`` (4, 4)."""
        return self.forward(q_joints, frames=(frame,))[frame]

    def points_in_pelvis(
        self, q_joints_batch: np.ndarray, frame: str, p_frame_point: np.ndarray | None = None
    ) -> np.ndarray:
        """Pelvis-frame positions (n, 3) of a point fixed in ``frame`` for a batch of joint vectors (n, 29).

        The lean loop (no dict of poses) used to sample workspaces: about 5-10 us per configuration.
        """
        q_batch = np.asarray(q_joints_batch, dtype=float)
        if q_batch.ndim != 2 or q_batch.shape[1] != NUM_JOINTS:
            raise KinematicsError(f"q_joints_batch must have shape (n, {NUM_JOINTS}), got {q_batch.shape}")
        frame_id = self._frame_id(frame)
        offset = np.zeros(3) if p_frame_point is None else np.asarray(p_frame_point, dtype=float).reshape(3)
        q_pin = np.tile(self._q_base, (len(q_batch), 1))
        q_pin[:, self._idx_q] = q_batch
        out = np.empty((len(q_batch), 3))
        model, data = self.model, self.data
        for i in range(len(q_batch)):
            pin.forwardKinematics(model, data, q_pin[i])
            placement = pin.updateFramePlacement(model, data, frame_id)
            out[i] = placement.rotation @ offset + placement.translation
        # The root sits at the identity (checked in __init__), so root coordinates are pelvis coordinates.
        return out

    def sonic_vr_points(self, q_joints: np.ndarray) -> SonicVrPoints:
        """SONIC's left wrist, right wrist and head targets in the pelvis frame for a joint vector."""
        poses = self.forward(q_joints, frames=tuple(SONIC_VR_POINTS))
        return SonicVrPoints(poses["sonic_left_wrist"], poses["sonic_right_wrist"], poses["sonic_head"])

    def T_pelvis_camera(self, q_joints: np.ndarray, mount, parent_body: str = "torso_link") -> np.ndarray:
        """Head camera pose in the pelvis frame (4, 4), optical convention as given by the mount.

        mount: a (4, 4) ``T_parent_camera``, or an object with ``T_parent_camera()`` and optionally
            ``parent_body`` (perception's CameraMount), which then overrides ``parent_body``.
        """
        if hasattr(mount, "T_parent_camera"):
            parent_body = getattr(mount, "parent_body", parent_body)
            mount = mount.T_parent_camera()
        return self.frame_pose(q_joints, parent_body) @ _check_transform(mount)

    def frame_jacobian(self, q_joints: np.ndarray, frame: str) -> np.ndarray:
        """Jacobian (6, 29) of a frame w.r.t. the 29 joints: rows [linear; angular] velocity of the frame
        origin, expressed in the pelvis axes [m/rad, rad/rad]."""
        # World-aligned axes are the pelvis axes: the root sits at the identity.
        return self._world_aligned_jacobian(self.to_pinocchio_q(q_joints), self._frame_id(frame))[:, self._idx_v]

    # --- inverse kinematics --------------------------------------------------------------------------
    def solve_arm_ik(
        self,
        side: Side,
        T_pelvis_target: np.ndarray,
        q_init: np.ndarray,
        *,
        frame: str | None = None,
        use_waist: bool = False,
        config: IkConfig = IkConfig(),
    ) -> IkResult:
        """Damped least-squares IK of one arm (and optionally the waist) to a pelvis-frame target.

        frame: controlled frame, default the side's SONIC wrist point (``sonic_<side>_wrist``)
        Only the arm (+ waist) entries of ``q_init`` change; every iterate is clipped to the limits.
        """
        names = arm_joint_names(side) + (WAIST_JOINT_NAMES if use_waist else ())  # validates side
        T_target = _check_transform(T_pelvis_target)
        frame_id = self._frame_id(frame or f"sonic_{side}_wrist")
        active = np.array([self.joint_index(n) for n in names])
        q = self.clamp(q_init).copy()
        weights = np.array([1.0, 1.0, 1.0] + [config.rotation_weight] * 3)  # (6,)
        best = None
        for iteration in range(config.max_iterations + 1):
            J = self._world_aligned_jacobian(self.to_pinocchio_q(q), frame_id)  # (6, nv), pelvis axes
            current = self.data.oMf[frame_id]  # T_pelvis_frame
            e_pos = T_target[:3, 3] - current.translation
            e_rot = pin.log3(T_target[:3, :3] @ current.rotation.T)
            pos_err, rot_err = float(np.linalg.norm(e_pos)), float(np.linalg.norm(e_rot))
            cost = pos_err + config.rotation_weight * rot_err
            if best is None or cost < best[0]:
                best = (cost, q.copy(), pos_err, rot_err, iteration)
            converged = pos_err < config.position_tolerance_m and (
                config.rotation_weight == 0.0 or rot_err < config.rotation_tolerance_rad
            )
            if converged or iteration == config.max_iterations:
                break
            A = weights[:, None] * J[:, self._idx_v[active]]  # (6, k)
            e = weights * np.concatenate([e_pos, e_rot])  # (6,)
            dq = A.T @ np.linalg.solve(A @ A.T + config.damping**2 * np.eye(6), e)  # (k,)
            step = np.max(np.abs(dq))
            if step > config.max_step_rad:
                dq *= config.max_step_rad / step
            q[active] = np.clip(q[active] + dq, self.q_lower[active], self.q_upper[active])
        _, q_best, pos_err, rot_err, iters = best
        ok = pos_err < config.position_tolerance_m and (
            config.rotation_weight == 0.0 or rot_err < config.rotation_tolerance_rad
        )
        return IkResult(q_best, pos_err, rot_err, iters, ok)

    # --- internals -----------------------------------------------------------------------------------
    def _frame_id(self, name: str) -> int:
        if not self.model.existFrame(name):
            valid = sorted({f.name for f in self.model.frames if f.type in (pin.FrameType.BODY, pin.FrameType.OP_FRAME)})
            raise KinematicsError(f"unknown frame {name!r}; valid frames: {', '.join(valid)}")
        return self.model.getFrameId(name)

    def _check_q(self, q_joints: np.ndarray) -> np.ndarray:
        q = np.asarray(q_joints, dtype=float)
        if q.shape != (NUM_JOINTS,) or not np.all(np.isfinite(q)):
            raise KinematicsError(f"q_joints must be {NUM_JOINTS} finite values in MuJoCo order, got shape {q.shape}")
        return q

    def _world_aligned_jacobian(self, q_pin: np.ndarray, frame_id: int) -> np.ndarray:
        """(6, nv) frame Jacobian in LOCAL_WORLD_ALIGNED; also refreshes every frame placement."""
        pin.computeJointJacobians(self.model, self.data, q_pin)
        pin.updateFramePlacements(self.model, self.data)
        return pin.getFrameJacobian(self.model, self.data, frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)


def _check_transform(T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise KinematicsError(f"expected a finite (4, 4) homogeneous transform, got shape {T.shape}")
    return T
