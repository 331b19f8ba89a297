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

from pipeline.frames import invert_transform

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


class LegIk:
    """Both legs' IK on a G1 kinematics object (its ``model``, ``to_pinocchio_q``, ``joint_index``).

    max_iterations: Newton iterations per leg and call [-]
    tolerance_m: a leg stops below this pose error (position + 0.1 m/rad x rotation) [m]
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

    def apply(self, q_joints: np.ndarray, q_legs: np.ndarray) -> np.ndarray:
        """A copy of the 29-vector with the 12 leg joints replaced."""
        q = np.array(q_joints, dtype=float, copy=True)
        q[self.leg_idx] = q_legs
        return q

    def solve(self, T_world_pelvis: np.ndarray, feet: dict[Side, np.ndarray], q_legs_init: np.ndarray) -> tuple[np.ndarray, float]:
        """Leg joints (12,) putting both ankle-roll links at ``feet`` (world (4, 4) poses), and the worst remaining
        error (position + 0.1 m/rad x rotation) [m]."""
        T_pelvis_world = invert_transform(T_world_pelvis)
        targets = {s: pin.SE3(T_pelvis_world @ feet[s]) for s in SIDES}
        q_pin = self.kin.to_pinocchio_q(self.apply(np.zeros(29), q_legs_init))
        for _ in range(self.max_iterations):
            pin.computeJointJacobians(self.model, self.data, q_pin)
            pin.updateFramePlacements(self.model, self.data)
            done = True
            for k, side in enumerate(SIDES):
                fid = self._ankle_fid[side]
                current = self.data.oMf[fid]
                e_pos = targets[side].translation - current.translation
                e_rot = pin.log3(targets[side].rotation @ current.rotation.T)
                if float(np.linalg.norm(e_pos) + 0.1 * np.linalg.norm(e_rot)) < self.tolerance_m:
                    continue
                done = False
                cols = self._idx_v[6 * k : 6 * k + 6]
                J = pin.getFrameJacobian(self.model, self.data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:, cols]
                Jw = _IK_WEIGHTS[:, None] * J
                dq = np.linalg.solve(Jw.T @ Jw + 1e-6 * np.eye(6), Jw.T @ (_IK_WEIGHTS * np.concatenate([e_pos, e_rot])))
                step = float(np.max(np.abs(dq)))
                if step > 0.3:  # far from the solution (a cold start): limit the step, Newton is local
                    dq *= 0.3 / step
                iq = self._idx_q[6 * k : 6 * k + 6]
                q_pin[iq] = np.clip(q_pin[iq] + dq, self._q_lo[6 * k : 6 * k + 6], self._q_hi[6 * k : 6 * k + 6])
            if done:
                break
        pin.framesForwardKinematics(self.model, self.data, q_pin)
        worst = 0.0
        for side in SIDES:
            current = self.data.oMf[self._ankle_fid[side]]
            e = float(np.linalg.norm(targets[side].translation - current.translation)
                      + 0.1 * np.linalg.norm(pin.log3(targets[side].rotation @ current.rotation.T)))  # fmt: skip
            worst = max(worst, e)
        return q_pin[self._idx_q].copy(), worst


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
