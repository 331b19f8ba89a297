"""Leg inverse kinematics of the simulated G1 for the gait (sim/gait.py): damped Newton of each 6-DoF leg to its ankle pose.

The legs are solved in the pelvis frame on the G1's Pinocchio model (built from Unitree's MJCF), warm-started from
the previous solution, so that at the gait's 1 kHz rate one or two iterations converge. Where the joint limits make a
pose unreachable, the foot's position (what keeps a stance foot from sliding) wins over its flatness: rotation errors
are weighted 0.3 m/rad.
"""
from __future__ import annotations

import math
from typing import Literal

import numpy as np
import pinocchio as pin


Side = Literal["left", "right"]
SIDES: tuple[Side, Side] = ("left", "right")
LEG_JOINT_NAMES: tuple[str, ...] = tuple(
    f"{side}_{j}_joint" for side in SIDES
    for j in ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
)  # fmt: skip
# Cold-start seed with bent knees (hip pitch -0.2, knee 0.4, ankle pitch -0.2): away from the straight-knee
# singularity, on the knee-forward branch.
BENT_KNEE_SEED = np.tile([-0.2, 0.0, 0.0, 0.4, -0.2, 0.0], 2)
_IK_WEIGHTS = np.array([1.0, 1.0, 1.0, 0.3, 0.3, 0.3])

try:  # the LAPACK gufunc np.linalg.solve calls (the same gesv), without its ~5 us of Python per call; a singular
    # system (impossible here: the damping makes it positive definite) would give non-finite joints, checked in solve
    from numpy.linalg._umath_linalg import solve1 as _solve
except ImportError:  # pragma: no cover - numpy without the private module
    _solve = np.linalg.solve


class LegIkError(ValueError):
    """Bad input to the leg IK (non-finite joints) or a model without the G1's 12 leg joints."""


class LegIk:
    """Both legs' IK on a G1 kinematics object (its ``model``, ``to_pinocchio_q``, ``joint_index``).

    max_iterations: Newton iterations per leg and call [-]
    tolerance_m: a leg stops below this pose error (position + 0.1 m/rad x rotation) [m]

    The ankle poses in the pelvis frame depend on the 12 leg joints alone, so the Newton iterations run on a reduced
    Pinocchio model of just those joints (the base, waist and arms locked at the model's neutral configuration): the
    same joint placements composed in the same order as on the full model, i.e. the same poses and Jacobians
    (tests/test_gait_equivalence.py), without the kinematics of the other 17 joints and 60 frames at every iteration.
    Each iteration's two 6x6 damped systems are solved as one block-diagonal 12x12 system (the legs share no joint, so
    its solution is the two legs' steps; a converged leg's block is zero and its step zero).
    """

    def __init__(self, kin, max_iterations: int = 8, tolerance_m: float = 1e-7) -> None:
        self.kin = kin
        self.model = kin.model
        self.data = kin.model.createData()
        self.max_iterations = int(max_iterations)
        self.tolerance_m = float(tolerance_m)
        self.leg_idx = np.array([kin.joint_index(n) for n in LEG_JOINT_NAMES])  # (12,) in the 29-vector
        joints = [self.model.joints[self.model.getJointId(n)] for n in LEG_JOINT_NAMES]
        self._idx_q = np.array([j.idx_q for j in joints])
        self._idx_v = np.array([j.idx_v for j in joints])
        self._q_lo = self.model.lowerPositionLimit[self._idx_q]
        self._q_hi = self.model.upperPositionLimit[self._idx_q]
        self._ankle_fid = {s: self.model.getFrameId(f"{s}_ankle_roll_link") for s in SIDES}
        leg_ids = {self.model.getJointId(n) for n in LEG_JOINT_NAMES}
        locked = [j for j in range(1, self.model.njoints) if j not in leg_ids]
        self.leg_model = pin.buildReducedModel(self.model, locked, pin.neutral(self.model))
        self.leg_data = self.leg_model.createData()
        leg_joints = [self.leg_model.joints[self.leg_model.getJointId(n)] for n in LEG_JOINT_NAMES]
        self._leg_iq = np.array([j.idx_q for j in leg_joints])  # LEG_JOINT_NAMES order -> reduced q
        self._leg_iv = np.array([j.idx_v for j in leg_joints])
        if self.leg_model.nq != 12 or not np.array_equal(self._leg_iq, np.arange(12)):
            raise LegIkError("the reduced leg model must hold the 12 leg joints in LEG_JOINT_NAMES order")
        self._leg_fid = tuple(self.leg_model.getFrameId(f"{s}_ankle_roll_link") for s in SIDES)
        self._damping12 = 1e-6 * np.eye(12)  # each leg's 1e-6 damping on the block-diagonal system

    def apply(self, q_joints: np.ndarray, q_legs: np.ndarray) -> np.ndarray:
        """A copy of the 29-vector with the 12 leg joints replaced."""
        q = np.array(q_joints, dtype=float, copy=True)
        q[self.leg_idx] = q_legs
        return q

    def solve(self, T_world_pelvis: np.ndarray, feet: dict[Side, np.ndarray], q_legs_init: np.ndarray) -> tuple[np.ndarray, float]:
        """Leg joints (12,) putting both ankle-roll links at ``feet`` (world (4, 4) poses), and the worst remaining
        error (position + 0.1 m/rad x rotation) [m]."""
        R_T = np.asarray(T_world_pelvis, dtype=float)[:3, :3].T  # pelvis-frame targets: R^T (p_foot - p), R^T R_foot
        p_pelvis = T_world_pelvis[:3, 3]
        targets = [(R_T.dot(feet[s][:3, 3] - p_pelvis), R_T.dot(feet[s][:3, :3])) for s in SIDES]
        q = np.array(q_legs_init, dtype=float, copy=True).reshape(-1)
        if q.shape != (12,) or not np.isfinite(q).all():
            raise LegIkError(f"q_legs_init must be 12 finite leg joints, got shape {q.shape}")
        model, data, tol, lwa = self.leg_model, self.leg_data, self.tolerance_m, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        fids, w_rows = self._leg_fid, _IK_WEIGHTS[:, None]
        lo, hi = self._q_lo, self._q_hi
        errors = [0.0, 0.0]
        converged = False
        aug = np.zeros((12, 13))  # [blockdiag(W J_left, W J_right) | W e]: both legs' normal equations in one product
        damping12 = self._damping12
        for _ in range(self.max_iterations):
            pin.computeJointJacobians(model, data, q)
            done = True
            for k in range(2):
                rows = slice(6 * k, 6 * k + 6)
                current = pin.updateFramePlacement(model, data, fids[k])
                p_t, R_t = targets[k]
                e_pos = p_t - current.translation
                e_rot = pin.log3(R_t.dot(current.rotation.T))
                err = math.sqrt(e_pos.dot(e_pos)) + 0.1 * math.sqrt(e_rot.dot(e_rot))  # np.linalg.norm's arithmetic
                errors[k] = err
                if err < tol:  # a converged leg: a zero block, its step is zero
                    aug[rows, rows] = 0.0
                    aug[rows, 12] = 0.0
                    continue
                done = False
                np.multiply(w_rows, pin.getFrameJacobian(model, data, fids[k], lwa)[:, rows], out=aug[rows, rows])
                aug[6 * k : 6 * k + 3, 12] = e_pos
                aug[6 * k + 3 : 6 * k + 6, 12] = e_rot
                aug[rows, 12] *= _IK_WEIGHTS
            if done:
                converged = True  # q is unchanged since the errors above were measured
                break
            normal = aug[:, :12].T.dot(aug)
            dq = _solve(normal[:, :12] + damping12, normal[:, 12])
            for k in range(2):
                step = max(map(abs, dq[6 * k : 6 * k + 6].tolist()))
                if step > 0.3:  # far from the solution (a cold start): limit the step, Newton is local
                    dq[6 * k : 6 * k + 6] *= 0.3 / step
            # Both legs' steps at once: the Jacobians above were all taken before either leg moved, and a leg that
            # converged adds zero (its joints stay inside their limits: they were clipped or warm-started there).
            q = np.minimum(np.maximum(q + dq, lo), hi)
        if not converged:
            pin.forwardKinematics(model, data, q)
            for k in range(2):
                current = pin.updateFramePlacement(model, data, self._leg_fid[k])
                p_t, R_t = targets[k]
                e_pos = p_t - current.translation
                e_rot = pin.log3(R_t.dot(current.rotation.T))
                errors[k] = math.sqrt(e_pos.dot(e_pos)) + 0.1 * math.sqrt(e_rot.dot(e_rot))
        if not np.isfinite(q).all():
            raise LegIkError("leg IK diverged to non-finite joints")
        worst = 0.0
        for err in errors:
            worst = max(worst, err)
        return q, worst


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
