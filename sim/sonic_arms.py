"""Waist and arm actuation of a G1 under SONIC: its PD gains, per-motor torque-speed curves and velocity limits.

SONIC's policy sends joint position targets at 50 Hz; the G1's motor drivers close a PD loop on
them, ``tau = kp (q_target - q) + kd (dq_target - dq)``, with gains from the motor's armature
(policy_parameters.hpp:19-59): ``kp = armature * wn^2``, ``kd = 2 zeta armature wn``, wn = 2 pi 10 Hz,
zeta = 2. On a joint whose inertia is its rotor's armature alone, that is a second-order system
with exactly that natural frequency and damping ratio; the G1's links add inertia, so the real arm
is slower, which is the point of modelling it.

A motor's torque falls linearly from its stall torque at rest to zero at its no-load speed when it
drives (torque and velocity of the same sign) and may brake with up to the stall torque; the joint's
velocity therefore cannot pass the no-load speed under its own power. Stall torques are the
MJCF's torque limits (Unitree's data), no-load speeds Unitree's URDF velocity limits (see
docs REFERENCE_NUMBERS.md): 5020 37 rad/s, 4010 22 rad/s, waist motor 32 rad/s.

:func:`configure_servos` writes the gains, a torque clamp and the target range into a compiled
MuJoCo model's position actuators; :class:`TorqueSpeedLimiter` updates the joint-level torque clamp
(which also bounds the actuator-routed gravity compensation, i.e. the whole motor torque) from the
joint velocities before every physics step.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

NATURAL_FREQ_RADPS = 10.0 * 2.0 * math.pi  # policy_parameters.hpp:46
DAMPING_RATIO = 2.0  # policy_parameters.hpp:47


@dataclass(frozen=True, kw_only=True)
class MotorClass:
    """One G1 motor type.

    name: Unitree's motor name; armature_kgm2: rotor inertia at the joint [kg m^2] (policy_parameters.hpp:40-43);
    stall_torque_nm: torque limit at rest [N m] (the G1 MJCF's actuatorfrcrange); no_load_speed_radps: speed at
    which the driving torque reaches zero [rad/s] (Unitree's URDF velocity limits)
    """

    name: str
    armature_kgm2: float
    stall_torque_nm: float
    no_load_speed_radps: float

    @property
    def kp(self) -> float:
        """Stiffness [N m/rad]: armature x (2 pi 10 Hz)^2 (policy_parameters.hpp:21)."""
        return self.armature_kgm2 * NATURAL_FREQ_RADPS**2

    @property
    def kd(self) -> float:
        """Damping [N m s/rad]: 2 zeta armature wn (policy_parameters.hpp:22)."""
        return 2.0 * DAMPING_RATIO * self.armature_kgm2 * NATURAL_FREQ_RADPS


MOTOR_5020 = MotorClass(name="5020", armature_kgm2=0.003609725, stall_torque_nm=25.0, no_load_speed_radps=37.0)
MOTOR_4010 = MotorClass(name="4010", armature_kgm2=0.00425, stall_torque_nm=5.0, no_load_speed_radps=22.0)
# Waist yaw: a 7520-14 (policy_parameters.hpp:122), 88 N m in the MJCF; waist roll and pitch: SONIC's gains are the
# 5020's (policy_parameters.hpp:123-124), the MJCF gives them 50 N m. The waist's no-load speed is 32 rad/s.
MOTOR_WAIST_YAW = MotorClass(name="7520-14", armature_kgm2=0.010177520, stall_torque_nm=88.0, no_load_speed_radps=32.0)
MOTOR_WAIST_RP = MotorClass(name="5020 (waist)", armature_kgm2=0.003609725, stall_torque_nm=50.0, no_load_speed_radps=32.0)


def motor_for_joint(joint_name: str) -> MotorClass:
    """The motor class of an upper-body joint (policy_parameters.hpp:122-138)."""
    if joint_name == "waist_yaw_joint":
        return MOTOR_WAIST_YAW
    if joint_name.startswith("waist"):
        return MOTOR_WAIST_RP
    if "wrist_pitch" in joint_name or "wrist_yaw" in joint_name:
        return MOTOR_4010
    if any(k in joint_name for k in ("shoulder", "elbow", "wrist_roll")):
        return MOTOR_5020
    raise KeyError(f"no SONIC motor class for joint {joint_name!r} (waist, shoulder, elbow and wrist joints only)")


def torque_bounds(motors_stall: np.ndarray, motors_no_load: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) motor torque (k,) [N m] at joint velocities dq (k,) [rad/s]: linear torque-speed curve.

    Driving with the motion the torque is at most stall (1 - |dq| / no_load) (negative beyond the no-load speed:
    back-EMF brakes); against the motion up to the stall torque.
    """
    frac = np.clip(1.0 - np.abs(dq) / motors_no_load, -1.0, 1.0)
    upper = np.where(dq > 0, motors_stall * frac, motors_stall)
    lower = np.where(dq < 0, -motors_stall * frac, -motors_stall)
    return lower, upper


def configure_servos(model, joint_names: tuple[str, ...] | list[str], actuator_ids: np.ndarray, joint_ids: np.ndarray,
                     motors: list[MotorClass]) -> None:  # fmt: skip
    """Write SONIC's PD gains into position actuators of a compiled model and enable the joint torque clamp.

    The target range is the joint range widened by a full stall torque over kp, so that a torque feed-forward
    folded into the target is not clipped near a joint limit.
    """
    if not len(joint_names) == len(actuator_ids) == len(joint_ids) == len(motors):
        raise ValueError("joint_names, actuator_ids, joint_ids and motors must have the same length")
    for a, j, motor in zip(actuator_ids, joint_ids, motors):
        kp, kd = motor.kp, motor.kd
        model.actuator_gainprm[a, :] = 0.0
        model.actuator_biasprm[a, :] = 0.0
        model.actuator_gainprm[a, 0] = kp
        model.actuator_biasprm[a, 1] = -kp
        model.actuator_biasprm[a, 2] = -kd
        lo, hi = model.jnt_range[j]
        margin = motor.stall_torque_nm / kp
        model.actuator_ctrlrange[a] = (lo - margin, hi + margin)
        model.actuator_ctrllimited[a] = 1
        # The actuator's own clamp is the stall torque; the joint clamp (which also bounds the actuator-routed
        # gravity compensation) follows the torque-speed curve.
        model.actuator_forcerange[a] = (-motor.stall_torque_nm, motor.stall_torque_nm)
        model.actuator_forcelimited[a] = 1
        model.jnt_actfrcrange[j] = (-motor.stall_torque_nm, motor.stall_torque_nm)
        model.jnt_actfrclimited[j] = 1


class TorqueSpeedLimiter:
    """Before each physics step: the joint torque clamp of every servo from its current velocity."""

    def __init__(self, joint_ids: np.ndarray, dof_adr: np.ndarray, motors: list[MotorClass]) -> None:
        self.joint_ids = np.asarray(joint_ids)
        self.dof_adr = np.asarray(dof_adr)
        self.stall = np.array([m.stall_torque_nm for m in motors])
        self.no_load = np.array([m.no_load_speed_radps for m in motors])
        self._neg_stall = -self.stall
        # Slices where the ids are consecutive (they are in Unitree's MJCF): this runs at 1 kHz.
        self._jnt = _contiguous(self.joint_ids)
        self._dof = _contiguous(self.dof_adr)

    def apply(self, model, data) -> None:
        """torque_bounds' curve, written into the joint clamps (the same arithmetic, fewer temporaries)."""
        dq = data.qvel[self._dof]
        # torque_bounds' clip to [-1, 1]: 1 - |dq| / no_load never exceeds 1, so only the lower bound can act
        driving = self.stall * np.maximum(1.0 - np.abs(dq) / self.no_load, -1.0)
        model.jnt_actfrcrange[self._jnt, 0] = np.where(dq < 0, -driving, self._neg_stall)
        model.jnt_actfrcrange[self._jnt, 1] = np.where(dq > 0, driving, self.stall)


def _contiguous(index: np.ndarray) -> slice | np.ndarray:
    idx = np.asarray(index, dtype=int).reshape(-1)
    if len(idx) > 0 and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx
