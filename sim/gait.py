"""Stepping legs for the simulated G1: footsteps from the base reference, LIPM/DCM CoM, swing feet, leg IK.

Each physics step the executor calls ``GaitGenerator.update(t, base_ref)`` with SONIC's root reference
(where its kinematic planner puts the pelvis) and gets the realised pelvis pose, the 12 leg joints and the
two feet. What it models, and from where:

- Footsteps: the swing foot lands where the base will be at touchdown plus half a step along the velocity
  (Raibert's neutral point, M. Raibert, "Legged robots that balance", MIT Press 1986), beside the base by
  half the stance width; the step time shortens with speed and then with the step-length limit.
- A stance foot never moves: it is fixed in the world from touchdown to lift-off.
- Swing feet follow a minimum-jerk path (Flash & Hogan 1985) to a target updated until 80 % of the swing,
  with a smooth apex of ``swing_height_m``.
- Centre of mass: the linear inverted pendulum (Kajita et al. 2003, "Biped walking pattern generation by
  using preview control of zero-moment point", ICRA) with the divergent component of motion
  xi = c + c_dot / omega planned backwards over the next footsteps with the ZMP at each stance sole's centre
  (Englsberger, Ott & Albu-Schaeffer 2015, "Three-dimensional bipedal walking control based on divergent
  component of motion", IEEE T-RO 31(2)); the CoM follows it (c_dot = -omega (c - xi)). From standing, the
  DCM first moves over the first stance foot while both feet stay planted. The pelvis is placed so that the
  whole-body CoM (legs, arms and racket, Pinocchio) lands on the LIPM CoM: lateral sway towards the stance
  foot, and roll/pitch leaning a fraction of the way into the CoM's acceleration. This is a kinematic
  pattern, as SONIC's planner output is: its whole-body dynamic consistency is what sim/feasibility.py
  checks (and, with the swing leg's momentum and the step-to-step transition left out, does not get yet:
  docs/BENCHMARKS.md).
- Vertical bob: each leg is at most ``leg_extension_max`` of its hip-to-ankle length (compass gait; Kuo
  2007, "The six determinants of gait and the inverted pendulum analogy", Human Movement Science 26): at
  touchdown the hip comes down for both legs to reach their feet, by a drop set by the step and the G1's
  leg length (from the model), and rises again over mid-stance.
- Leg joints: damped Newton IK of each 6-DoF leg to its foot pose with Pinocchio.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np
import pinocchio as pin

from pipeline.frames import GRAVITY_MPS2, invert_transform, make_transform, rot_z, wrap_angle
from pipeline.kinematics.g1 import G1Kinematics
from sim.feasibility import FootGeometry, whole_body_model

Side = Literal["left", "right"]
Stance = Literal["double", "left", "right"]
SIDES: tuple[Side, Side] = ("left", "right")
LEG_JOINT_NAMES: tuple[str, ...] = tuple(
    f"{side}_{j}_joint" for side in SIDES
    for j in ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
)  # fmt: skip


class GaitError(ValueError):
    """Bad input to the gait generator: non-finite reference, time going backwards, unusable model."""


@dataclass(frozen=True, kw_only=True, eq=False)
class BaseReference:
    """SONIC's root reference at one instant (its kinematic planner's pelvis motion).

    p_world_xy: pelvis position on the ground plane (2,) [m]
    yaw_rad: heading [rad]
    height_m: pelvis height above the ground [m] (SONIC's default 0.78874)
    v_world_xy: planar velocity (2,) [m/s]
    yaw_rate_radps: heading rate [rad/s]
    """

    p_world_xy: np.ndarray
    yaw_rad: float
    height_m: float = 0.78874
    v_world_xy: np.ndarray = field(default_factory=lambda: np.zeros(2))
    yaw_rate_radps: float = 0.0


@dataclass(frozen=True, kw_only=True)
class GaitConfig:
    """Stepping parameters.

    step_time_slow_s: step (half gait cycle) duration at rest speed [s]; unitree_rl_gym's G1 walking policy
        uses a 0.8 s gait period, i.e. 0.4 s steps
    step_time_fast_s: step duration at ``fast_speed_mps`` and above [s]; human running cadence is about
        3 steps/s (Cavanagh & Kram 1989, Med. Sci. Sports Exerc. 21(4)), i.e. 0.33 s; 0.3 s
    fast_speed_mps: speed at which the step time reaches its fast value [m/s] (Unitree's G1 top speed, 2)
    min_step_time_s: the step time never goes below this, even when the step-length limit asks for it [s]
    max_step_length_m: largest distance between successive footholds of opposite feet along the motion [m]
        (humans: step length about 0.45 body heights at fast walking; the G1 is 1.32 m tall: 0.6)
    max_lateral_step_m: largest sideways widening of the stance in one step [m]: the ankle roll's +/-0.26 rad
        range (Unitree's MJCF) keeps a flat foot only while the leg's abduction stays under about 15 deg,
        i.e. about 0.16 m per leg at walking height
    stance_width_m: lateral distance between the ankles at rest [m]; None: the hips' spacing from the model
        (0.237 for Unitree's G1: feet under the hip-roll joints)
    min_foot_separation_m: the feet never come laterally closer than this (ankle to ankle) [m]
    max_step_yaw_rad: largest heading change of a foot in one step [rad] (hip yaw)
    swing_height_m: apex of the swing foot above the ground [m] (unitree_rl_gym's G1 feet_swing_height 0.08)
    leg_extension_max: fraction of the full hip-to-ankle length the stance leg uses at mid-stance [-]
        (0.98: knee bent about 23 deg; a straight knee is a singularity of the leg, and the hip's roll and yaw
        offsets make the reach vary by a few mm with the hip angles)
    start_speed_mps: base speed above which the robot steps [m/s]
    start_shift_s: from standing, both feet stay planted this long while the DCM moves over the first stance
        foot before the swing foot lifts, and after the last step it moves back between the feet over this
        time [s] (a LIPM cannot lift a foot with its DCM outside the other foot);
        human gait initiation takes 0.3-0.5 s to lift-off (Jian, Winter et al. 1993, "Trajectory of the body
        COG and COP during initiation and termination of gait", Gait & Posture 1(1))
    restep_position_m, restep_yaw_rad: standing still, a foot this far from its place under the base steps [m, rad]
    dcm_horizon_steps: footsteps in the DCM plan, the current one included [-] (each later step's influence
        shrinks by exp(-omega T) = 0.23 at 0.4 s)
    tilt_gain: fraction of the lean angle atan(a / g) into the CoM acceleration the pelvis takes [-]; the
        policy holds the trunk nearly upright: 0.1 gives about 1 deg of roll and pitch in walking at 1 m/s (human
        pelvic obliquity is about +/-4 deg and tilt +/-2 deg, Perry & Burnfield, "Gait Analysis", 2010)
    tilt_time_constant_s: first-order lag of that lean [s]: the weight moves between the feet over the
        double-support phase, 10-20 % of the step time in human walking (Perry & Burnfield), which this
        model's instantaneous support exchange leaves out (the ZMP jumps between the feet)
    swing_knee_slack_m: in mid-swing the pelvis may be this much higher than the swing leg could reach with its
        foot on the ground [m] (the knee folds, the foot rises above its profile as needed); the bound is exact
        at lift-off and touchdown
    ik_max_iterations: Newton iterations per leg and update [-]
    ik_tolerance_m: a leg's IK stops below this pose error (position + 0.1 m x rotation) [m]
    """

    step_time_slow_s: float = 0.40
    step_time_fast_s: float = 0.30
    fast_speed_mps: float = 2.0
    min_step_time_s: float = 0.25
    max_step_length_m: float = 0.60
    max_lateral_step_m: float = 0.30
    stance_width_m: float | None = None
    min_foot_separation_m: float = 0.16
    max_step_yaw_rad: float = 0.8
    swing_height_m: float = 0.08
    leg_extension_max: float = 0.98
    start_speed_mps: float = 0.05
    start_shift_s: float = 0.35
    restep_position_m: float = 0.04
    restep_yaw_rad: float = 0.15
    dcm_horizon_steps: int = 4
    tilt_gain: float = 0.1
    tilt_time_constant_s: float = 0.1
    swing_knee_slack_m: float = 0.03
    ik_max_iterations: int = 8
    ik_tolerance_m: float = 1e-7


class FootState(NamedTuple):
    """A foot on the ground plane: ankle position (2,) [m] and heading [rad]."""

    p_xy: np.ndarray
    yaw: float


class GaitState(NamedTuple):
    """What ``GaitGenerator.update`` returns.

    t_s: time [s]
    q_legs: the 12 leg joints (LEG_JOINT_NAMES order: left hip pitch .. ankle roll, then right) [rad]
    T_world_pelvis: realised pelvis pose (4, 4)
    T_world_left_foot, T_world_right_foot: ankle-roll link poses (4, 4)
    stance: which feet are planted: "double", or the planted foot in single support
    swing_phase: progress of the current step in [0, 1] (0 while standing) [-]
    p_world_com: LIPM centre of mass (3,) [m]
    p_world_zmp: LIPM zero-moment point on the ground (2,) [m]
    p_world_dcm: divergent component of motion (2,) [m]
    footholds: the next planned footholds, ankle positions (k, 3) [m] and their sides
    ik_error_m: largest remaining leg IK error (position + 0.1 m/rad x rotation) [m]
    step_count: footsteps completed since reset [-]
    """

    t_s: float
    q_legs: np.ndarray
    T_world_pelvis: np.ndarray
    T_world_left_foot: np.ndarray
    T_world_right_foot: np.ndarray
    stance: Stance
    swing_phase: float
    p_world_com: np.ndarray
    p_world_zmp: np.ndarray
    p_world_dcm: np.ndarray
    footholds: tuple[tuple[Side, np.ndarray], ...]
    ik_error_m: float
    step_count: int

    def planted_feet(self) -> tuple[np.ndarray, ...]:
        """Ankle poses (4, 4) of the feet on the ground."""
        if self.stance == "double":
            return (self.T_world_left_foot, self.T_world_right_foot)
        return (self.T_world_left_foot,) if self.stance == "left" else (self.T_world_right_foot,)


def minimum_jerk(s: float) -> float:
    """Minimum-jerk blend 10 s^3 - 15 s^4 + 6 s^5 of s in [0, 1] (zero velocity and acceleration at the ends)."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


class GaitGenerator:
    """Footstep planner, LIPM/DCM CoM, swing feet and leg IK for Unitree's G1 (see the module docstring)."""

    def __init__(self, kin: G1Kinematics, config: GaitConfig | None = None, foot: FootGeometry | None = None) -> None:
        self.config = cfg = config or GaitConfig()
        self.foot = foot or FootGeometry()
        self.kin = kin
        self.model = kin.model
        self.data = kin.model.createData()
        self._leg_idx = np.array([kin.joint_index(n) for n in LEG_JOINT_NAMES])  # (12,) in the 29-vector
        joints = [self.model.joints[self.model.getJointId(n)] for n in LEG_JOINT_NAMES]
        self._leg_idx_q = np.array([j.idx_q for j in joints])
        self._leg_idx_v = np.array([j.idx_v for j in joints])
        self._q_lo = self.model.lowerPositionLimit[self._leg_idx_q]
        self._q_hi = self.model.upperPositionLimit[self._leg_idx_q]
        self._ankle_fid = {s: self.model.getFrameId(f"{s}_ankle_roll_link") for s in SIDES}
        # Leg geometry from the model at the zero pose (pelvis frame).
        zero = kin.forward(np.zeros(29), frames=("left_hip_pitch_link", "left_ankle_roll_link"))
        p_hip, p_ankle = zero["left_hip_pitch_link"][:3, 3], zero["left_ankle_roll_link"][:3, 3]
        self.leg_length_m = float(np.linalg.norm(p_ankle - p_hip))  # hip pitch to ankle roll (0.656 m)
        self._hip_z = float(-p_hip[2])  # hip pitch joint below the pelvis origin [m]
        self._p_pelvis_hip = {s: p_hip * np.array([1.0, 1.0 if s == "left" else -1.0, 1.0]) for s in SIDES}
        self._hip_to_ankle_dy = float(abs(p_ankle[1] - p_hip[1]))  # lateral offset of the leg [m]
        self.stance_width_m = cfg.stance_width_m if cfg.stance_width_m is not None else float(2 * abs(p_ankle[1]))
        q_ready = kin.ready_q()
        self._q_body = q_ready.copy()
        self._wb_model = whole_body_model(kin)  # with the racket, for the CoM
        self._wb_data = self._wb_model.createData()
        com = pin.centerOfMass(self._wb_model, self._wb_data, kin.to_pinocchio_q(q_ready))
        self._p_pelvis_com = np.asarray(com).copy()  # CoM in the pelvis frame at the ready pose (3,)
        self.mass_kg = float(pin.computeTotalMass(self.model))
        self._sole_centre_x = float(self.foot.p_ankle_sole_centre[0])
        self.reset(BaseReference(p_world_xy=np.zeros(2), yaw_rad=0.0))

    # --- geometry helpers ---------------------------------------------------------------------------
    def pelvis_height_cap_m(self, horizontal_offset_m: float = 0.0, lateral_extra_m: float = 0.0) -> float:
        """Highest pelvis [m] from which a leg reaches a flat foot offset horizontally from under its hip."""
        reach = self.config.leg_extension_max * self.leg_length_m
        dy = self._hip_to_ankle_dy + lateral_extra_m
        h2 = reach * reach - dy * dy - horizontal_offset_m * horizontal_offset_m
        return self.foot.sole_depth_m + self._hip_z + math.sqrt(max(h2, 0.0))

    def step_time_s(self, speed_mps: float) -> float:
        """Step duration [s] at a planar speed: slower to faster cadence, then shortened by the length limit."""
        cfg = self.config
        blend = min(max(speed_mps / cfg.fast_speed_mps, 0.0), 1.0)
        t = cfg.step_time_slow_s + (cfg.step_time_fast_s - cfg.step_time_slow_s) * blend
        if speed_mps > 1e-6:
            t = min(t, cfg.max_step_length_m / speed_mps)
        return max(t, cfg.min_step_time_s)

    def _nominal_foot(self, side: Side, p_base_xy: np.ndarray, yaw: float, lead_xy: np.ndarray) -> np.ndarray:
        """Ankle position (2,) of a foot placed under the CoM of a base pose, half the width to its side."""
        sign = 1.0 if side == "left" else -1.0
        R = rot_z(yaw)[:2, :2]
        offset = np.array([self._p_pelvis_com[0] - self._sole_centre_x, self._p_pelvis_com[1] + sign * 0.5 * self.stance_width_m])
        return p_base_xy + R @ offset + lead_xy

    # --- lifecycle ----------------------------------------------------------------------------------
    def reset(self, base_ref: BaseReference, t_s: float = 0.0) -> None:
        """Stand with both feet planted under the base reference; forget all motion."""
        p, yaw = self._check_ref(base_ref)
        self._feet = {s: FootState(self._nominal_foot(s, p, yaw, np.zeros(2)), yaw) for s in SIDES}
        self._t = t_s
        self._stepping = False
        self._swing: Side = "left"
        self._t0 = t_s
        self._T = self.config.step_time_slow_s
        self._lift = self._feet["left"]
        self._target = self._feet["left"]
        self._frozen = False
        c = p + rot_z(yaw)[:2, :2] @ self._p_pelvis_com[:2]
        self._com = c.copy()
        self._dcm = c.copy()
        self._zmp = c.copy()
        self._tilt = np.zeros(2)  # pitch, roll [rad]
        self._xi_stop = c.copy()
        self._com_correction = np.zeros(2)
        self._com_z = float(base_ref.height_m + self._p_pelvis_com[2])
        self._t_stop = -math.inf
        # Cold-start seed with bent knees (hip pitch -0.2, knee 0.4, ankle pitch -0.2): away from the
        # straight-knee singularity, on the knee-forward branch.
        self._q_legs = np.tile([-0.2, 0.0, 0.0, 0.4, -0.2, 0.0], 2)
        self._steps = 0
        for _ in range(5):
            T_pelvis = self._pelvis_pose(base_ref, 0.0)
            self._q_legs = self._solve_legs(T_pelvis, self._foot_poses(0.0))[0]
            self._correct_com(T_pelvis)

    # --- per step -----------------------------------------------------------------------------------
    def update(self, t_s: float, base_ref: BaseReference, q_joints: np.ndarray | None = None) -> GaitState:
        """Advance to time ``t_s`` [s] under the base reference and return the legs, pelvis and feet.

        q_joints: the current 29 joints (waist and arms matter, the legs are ignored), so that the pelvis is
            placed where the whole-body CoM, racket included, follows the LIPM; None: the ready posture
        """
        p, yaw = self._check_ref(base_ref)
        if q_joints is not None:
            q = np.asarray(q_joints, dtype=float)
            if q.shape != (29,) or not np.all(np.isfinite(q)):
                raise GaitError(f"q_joints must be 29 finite joint values, got shape {q.shape}")
            self._q_body = q.copy()
        if t_s < self._t - 1e-12:
            raise GaitError(f"time must not go backwards: {t_s} after {self._t}")
        dt = t_s - self._t
        self._t = t_s
        v = np.asarray(base_ref.v_world_xy, dtype=float)
        speed = float(np.linalg.norm(v))
        self._schedule(t_s, base_ref, p, yaw, v, speed)
        phase = self._phase(t_s)
        if self._stepping and not self._frozen:
            self._target = self._plan_foothold(self._swing, t_s, base_ref, p, yaw, v)
            if phase >= 0.8:
                self._frozen = True
        footholds = self._advance_com(t_s, dt, base_ref, p, yaw, v)
        T_pelvis = self._pelvis_pose(base_ref, phase)
        feet = self._foot_poses(phase)
        self._lift_swing_foot(T_pelvis, feet)
        self._q_legs, ik_err = self._solve_legs(T_pelvis, feet)
        self._correct_com(T_pelvis)
        stance: Stance = "double" if not self._lifted(t_s) else self._other(self._swing)
        com3 = np.array([self._com[0], self._com[1], self._com_z])
        return GaitState(t_s, self._q_legs.copy(), T_pelvis, feet["left"], feet["right"], stance,
                         phase if self._stepping else 0.0, com3, self._zmp.copy(), self._dcm.copy(),
                         footholds, ik_err, self._steps)  # fmt: skip

    def apply_legs(self, q_joints: np.ndarray, q_legs: np.ndarray) -> np.ndarray:
        """A copy of the 29-vector with the 12 leg joints replaced."""
        q = np.array(q_joints, dtype=float, copy=True)
        q[self._leg_idx] = q_legs
        return q

    def _correct_com(self, T_world_pelvis: np.ndarray) -> None:
        """Move the pelvis correction by the gap between the LIPM CoM and the whole-body CoM (racket included)
        of this step's configuration; the next step's pelvis uses it (a 1-step lag of a slowly varying shift)."""
        q_pin = self.kin.to_pinocchio_q(self.apply_legs(self._q_body, self._q_legs))
        c_pelvis = np.asarray(pin.centerOfMass(self._wb_model, self._wb_data, q_pin))
        c_world = T_world_pelvis[:3, :3] @ c_pelvis + T_world_pelvis[:3, 3]
        # Half-gain update (the legs move with the pelvis, so the full gap would overshoot), bounded.
        correction = self._com_correction + 0.5 * (self._com - c_world[:2])
        n = float(np.linalg.norm(correction))
        self._com_correction = correction if n < 0.1 else correction * (0.1 / n)
        self._com_z = float(c_world[2])

    # --- step scheduling ----------------------------------------------------------------------------
    @staticmethod
    def _other(side: Side) -> Side:
        return "right" if side == "left" else "left"

    def _lifted(self, t_s: float) -> bool:
        """A swing foot is off the ground (single support)."""
        return self._stepping and t_s > self._t0

    def _phase(self, t_s: float) -> float:
        return min(max((t_s - self._t0) / self._T, 0.0), 1.0) if self._stepping else 0.0

    def _needs_step(self, p: np.ndarray, yaw: float, speed: float, yaw_rate: float) -> Side | None:
        """Which foot should step now (None: stand)."""
        cfg = self.config
        worst, worst_err = None, 0.0
        for side in SIDES:
            nominal = self._nominal_foot(side, p, yaw, np.zeros(2))
            err = float(np.linalg.norm(self._feet[side].p_xy - nominal))
            yaw_err = abs(wrap_angle(self._feet[side].yaw - yaw))
            score = max(err / cfg.restep_position_m, yaw_err / cfg.restep_yaw_rad)
            if score > worst_err:
                worst, worst_err = side, score
        if speed > cfg.start_speed_mps or abs(yaw_rate) > 0.2 or worst_err > 1.0:
            return worst or "left"
        return None

    def _schedule(self, t_s: float, ref: BaseReference, p: np.ndarray, yaw: float, v: np.ndarray, speed: float) -> None:
        while self._stepping and t_s >= self._t0 + self._T - 1e-12:
            self._feet[self._swing] = self._target  # touchdown: the foot is fixed from here on
            self._steps += 1
            t_land = self._t0 + self._T
            nxt = self._needs_step(p, yaw, speed, ref.yaw_rate_radps)
            if nxt is None:
                self._stepping = False
                break
            self._start_step(self._other(self._swing), t_land, speed)
        if not self._stepping:
            side = self._needs_step(p, yaw, speed, ref.yaw_rate_radps)
            if side is not None:
                # The first step goes with the foot on the side of the motion (sideways: the leading foot).
                if speed > self.config.start_speed_mps:
                    lateral = float((rot_z(yaw)[:2, :2].T @ v)[1])
                    side = "left" if lateral > 0.02 else ("right" if lateral < -0.02 else side)
                self._start_step(side, t_s + self.config.start_shift_s, speed)

    def _start_step(self, side: Side, t0: float, speed: float) -> None:
        self._stepping = True
        self._swing = side
        self._t0 = t0
        self._T = self.step_time_s(speed)
        self._lift = self._feet[side]
        self._target = self._lift
        self._frozen = False

    def _step_width(self, yaw: float, v: np.ndarray) -> float:
        """Lateral distance between the ankles at touchdown [m]: the stance width, widened by the sideways
        distance of one step, so that stepping sideways the trailing foot's closing step still leaves a full
        stance width (the leading foot steps out by w + 2 v_y T, the trailing one closes to w)."""
        v_lateral = float(rot_z(yaw)[:2, 1] @ v)
        return self.stance_width_m + abs(v_lateral) * self._T

    def _plan_foothold(self, side: Side, t_s: float, ref: BaseReference, p: np.ndarray, yaw: float,
                       v: np.ndarray, t_land: float | None = None, stance: FootState | None = None) -> FootState:  # fmt: skip
        """Foothold of ``side`` landing at ``t_land`` (default: the current step's end): beside where the base
        will be then, half a step ahead along its velocity (Raibert's neutral point), within the step limits."""
        cfg = self.config
        t_land = self._t0 + self._T if t_land is None else t_land
        remaining = max(t_land - t_s, 0.0)
        yaw_land = yaw + ref.yaw_rate_radps * remaining
        stance = stance or self._feet[self._other(side)]
        foot_yaw = stance.yaw + float(np.clip(wrap_angle(yaw_land - stance.yaw), -cfg.max_step_yaw_rad, cfg.max_step_yaw_rad))
        sign = 1.0 if side == "left" else -1.0
        p_land = p + v * remaining
        R_land = rot_z(yaw_land)[:2, :2]
        c_land = p_land + R_land @ self._p_pelvis_com[:2] + v * (0.5 * self._T)  # CoM at mid-stance
        sole = c_land + R_land[:, 1] * (sign * 0.5 * self._step_width(yaw_land, v))
        target = sole - rot_z(foot_yaw)[:2, :2] @ np.array([self._sole_centre_x, 0.0])
        # Limits in the stance foot's frame: length, sideways reach, no crossing.
        R = rot_z(stance.yaw)[:2, :2]
        rel = R.T @ (target - stance.p_xy)
        rel[0] = float(np.clip(rel[0], -cfg.max_step_length_m, cfg.max_step_length_m))
        lateral_dist = float(np.clip(sign * rel[1], cfg.min_foot_separation_m, self.stance_width_m + cfg.max_lateral_step_m))
        rel[1] = sign * lateral_dist
        return FootState(stance.p_xy + R @ rel, foot_yaw)

    # --- centre of mass -----------------------------------------------------------------------------
    def _omega(self, ref: BaseReference) -> float:
        z_com = min(self.pelvis_height_cap_m(), ref.height_m) + self._p_pelvis_com[2]
        return math.sqrt(GRAVITY_MPS2 / max(z_com, 0.2))

    def _sole_centre(self, foot: FootState) -> np.ndarray:
        return foot.p_xy + rot_z(foot.yaw)[:2, :2] @ np.array([self._sole_centre_x, 0.0])

    def _dcm_plan(self, t_s: float, ref: BaseReference, p: np.ndarray, yaw: float, v: np.ndarray,
                  omega: float) -> tuple[np.ndarray, list[tuple[Side, np.ndarray]]]:  # fmt: skip
        """DCM reference of the current step and the planned footholds (Englsberger 2015): the ZMP sits at
        each stance sole's centre; xi_eos of each step follows backwards from the next, ending at rest over
        the middle of the last two soles."""
        cfg = self.config
        r = [self._sole_centre(self._feet[self._other(self._swing)])]
        remaining = max(self._t0 + self._T - t_s, 0.0)
        prev, side, t_land = self._target, self._swing, self._t0 + self._T
        footholds = [(side, np.array([prev.p_xy[0], prev.p_xy[1], self.foot.sole_depth_m]))]
        r.append(self._sole_centre(prev))
        for _ in range(cfg.dcm_horizon_steps - 2):
            side = self._other(side)
            t_land += self._T
            nxt = self._plan_foothold(side, t_s, ref, p, yaw, v, t_land=t_land, stance=prev)
            footholds.append((side, np.array([nxt.p_xy[0], nxt.p_xy[1], self.foot.sole_depth_m])))
            r.append(self._sole_centre(nxt))
            prev = nxt
        xi_eos = 0.5 * (r[-1] + r[-2])
        decay = math.exp(-omega * self._T)  # every planned step after the current one lasts T
        for i in range(len(r) - 1, 0, -1):
            xi_eos = r[i] + decay * (xi_eos - r[i])
        return r[0] + math.exp(-omega * remaining) * (xi_eos - r[0]), footholds

    def _advance_com(self, t_s: float, dt: float, ref: BaseReference, p: np.ndarray, yaw: float,
                     v: np.ndarray) -> tuple[tuple[Side, np.ndarray], ...]:  # fmt: skip
        """Move the DCM along its plan and the CoM after it (c_dot = -omega (c - xi)); the ZMP is what that
        motion implies, xi - xi_dot / omega (the stance sole's centre while the plan holds)."""
        cfg = self.config
        omega = self._omega(ref)
        c_ref = p + rot_z(yaw)[:2, :2] @ self._p_pelvis_com[:2]
        footholds: list[tuple[Side, np.ndarray]] = []
        if self._stepping:
            xi, footholds = self._dcm_plan(t_s, ref, p, yaw, v, omega)
            if t_s < self._t0:  # gait initiation: the weight moves over the first stance foot
                s = minimum_jerk(1.0 - (self._t0 - t_s) / cfg.start_shift_s)
                xi = c_ref + s * (xi - c_ref)
            self._xi_stop = xi
            self._t_stop = t_s
        else:
            s = minimum_jerk((t_s - self._t_stop) / cfg.start_shift_s)
            xi = self._xi_stop + s * (c_ref - self._xi_stop)
        if dt > 0.0:
            xi_dot = (xi - self._dcm) / dt
            self._zmp = xi - xi_dot / omega
            self._com = xi + (self._com - xi) * math.exp(-omega * dt)
            a_com = omega * omega * (self._com - self._zmp)
            a_base = rot_z(yaw)[:2, :2].T @ a_com
            lean = np.array([math.atan(a_base[0] / GRAVITY_MPS2), -math.atan(a_base[1] / GRAVITY_MPS2)]) * cfg.tilt_gain
            alpha = 1.0 - math.exp(-dt / cfg.tilt_time_constant_s)
            self._tilt = self._tilt + alpha * (lean - self._tilt)
        self._dcm = xi
        return tuple(footholds)

    # --- pelvis and feet ----------------------------------------------------------------------------
    def _pelvis_pose(self, ref: BaseReference, phase: float) -> np.ndarray:
        """Pelvis on the LIPM CoM (corrected so the whole-body CoM lands there), leaning into its acceleration,
        as high as the reference and both legs allow."""
        pitch, roll = self._tilt
        R = rot_z(ref.yaw_rad) @ _rot_y(pitch) @ _rot_x(roll)
        p_xy = self._com - (R @ self._p_pelvis_com)[:2] + self._com_correction
        feet = self._foot_poses(phase)
        # Compass gait: a leg reaches at most leg_extension_max of its length from its hip to its ankle on the
        # ground. The swing leg shortens by bending its knee: its constraint (for its foot's current place,
        # on the ground) is relaxed by up to swing_knee_slack_m in mid-swing and is exact at lift-off and
        # touchdown. A soft minimum (scale 2 cm, always below the true minimum) keeps the height smooth.
        reach = self.config.leg_extension_max * self.leg_length_m
        terms = [min(ref.height_m, self.pelvis_height_cap_m())]
        for side in SIDES:
            p_hip = R @ self._p_pelvis_hip[side]
            d_xy = p_xy + p_hip[:2] - feet[side][:2, 3]
            h = self.foot.sole_depth_m - p_hip[2] + math.sqrt(max(reach * reach - float(d_xy @ d_xy), 0.0))
            if self._lifted(self._t) and side == self._swing:
                h += self.config.swing_knee_slack_m * 4.0 * min(phase, 1.0 - phase) ** 2
            terms.append(h)
        k = 0.02
        m = min(terms)
        z = m - k * math.log(sum(math.exp(-(t - m) / k) for t in terms))
        return make_transform(R, np.array([p_xy[0], p_xy[1], z]))

    def _lift_swing_foot(self, T_world_pelvis: np.ndarray, feet: dict[Side, np.ndarray]) -> None:
        """Raise the swing foot above its nominal profile where the pelvis is too high for the leg to reach it
        lower (the knee folds the foot up as the stance leg vaults the pelvis over the stance foot)."""
        if not self._lifted(self._t):
            return
        foot = feet[self._swing]
        p_hip = T_world_pelvis[:3, :3] @ self._p_pelvis_hip[self._swing] + T_world_pelvis[:3, 3]
        d_xy = p_hip[:2] - foot[:2, 3]
        reach = self.config.leg_extension_max * self.leg_length_m
        z_needed = p_hip[2] - math.sqrt(max(reach * reach - float(d_xy @ d_xy), 0.0))
        foot[2, 3] = max(foot[2, 3], z_needed)

    def _foot_poses(self, phase: float) -> dict[Side, np.ndarray]:
        poses = {}
        for side in SIDES:
            foot = self._feet[side]
            z = self.foot.sole_depth_m
            if self._stepping and side == self._swing:
                s = minimum_jerk(phase)
                p_xy = self._lift.p_xy + s * (self._target.p_xy - self._lift.p_xy)
                yaw = self._lift.yaw + s * wrap_angle(self._target.yaw - self._lift.yaw)
                z += self.config.swing_height_m * 64.0 * (phase * (1.0 - phase)) ** 3
                foot = FootState(p_xy, yaw)
            poses[side] = make_transform(rot_z(foot.yaw), np.array([foot.p_xy[0], foot.p_xy[1], z]))
        return poses

    # --- leg IK -------------------------------------------------------------------------------------
    def _solve_legs(self, T_world_pelvis: np.ndarray, feet: dict[Side, np.ndarray]) -> tuple[np.ndarray, float]:
        """Newton IK of both legs (warm-started) to the ankle poses; returns q_legs (12,) and the worst error."""
        cfg = self.config
        T_pelvis_world = invert_transform(T_world_pelvis)
        targets = {s: pin.SE3(T_pelvis_world @ feet[s]) for s in SIDES}
        q_pin = self.kin.to_pinocchio_q(self.apply_legs(np.zeros(29), self._q_legs))
        errors = {s: math.inf for s in SIDES}
        for _ in range(cfg.ik_max_iterations):
            pin.computeJointJacobians(self.model, self.data, q_pin)
            pin.updateFramePlacements(self.model, self.data)
            done = True
            for k, side in enumerate(SIDES):
                fid = self._ankle_fid[side]
                current = self.data.oMf[fid]
                e_pos = targets[side].translation - current.translation
                e_rot = pin.log3(targets[side].rotation @ current.rotation.T)
                errors[side] = float(np.linalg.norm(e_pos) + 0.1 * np.linalg.norm(e_rot))
                if errors[side] < cfg.ik_tolerance_m:
                    continue
                done = False
                cols = self._leg_idx_v[6 * k : 6 * k + 6]
                J = pin.getFrameJacobian(self.model, self.data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:, cols]
                # Rotation weighted 0.3 m/rad: where the joint limits make the pose unreachable, the foot's
                # position (what keeps it from sliding) wins over its flatness.
                W = _IK_WEIGHTS
                Jw = W[:, None] * J
                dq = np.linalg.solve(Jw.T @ Jw + 1e-6 * np.eye(6), Jw.T @ (W * np.concatenate([e_pos, e_rot])))
                step = float(np.max(np.abs(dq)))
                if step > 0.3:  # far from the solution (a cold start): limit the step, Newton is local
                    dq *= 0.3 / step
                iq = self._leg_idx_q[6 * k : 6 * k + 6]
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
        return q_pin[self._leg_idx_q].copy(), worst

    @staticmethod
    def _check_ref(ref: BaseReference) -> tuple[np.ndarray, float]:
        p = np.asarray(ref.p_world_xy, dtype=float).reshape(-1)
        v = np.asarray(ref.v_world_xy, dtype=float).reshape(-1)
        vals = [ref.yaw_rad, ref.height_m, ref.yaw_rate_radps]
        if p.shape != (2,) or v.shape != (2,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(v)) and np.all(np.isfinite(vals))):
            raise GaitError(f"base reference must be finite with 2-vectors for position and velocity, got {ref!r}")
        if not 0.2 <= ref.height_m <= 1.0:
            raise GaitError(f"base reference height {ref.height_m} m is outside [0.2, 1.0] m")
        return p, float(ref.yaw_rad)


_IK_WEIGHTS = np.array([1.0, 1.0, 1.0, 0.3, 0.3, 0.3])


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
