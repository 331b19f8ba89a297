"""Stepping legs for the simulated G1: footsteps, a LIPM/DCM centre of mass through double support, swing feet, leg IK.

Each physics step the executor calls ``GaitGenerator.update(t, base_ref, q_joints)`` with SONIC's root reference
(where its kinematic planner puts the pelvis) and gets the realised pelvis pose, the 12 leg joints and the feet.
The stages, one module each:

- sim/gait_footsteps.py: step timing and footholds from the base reference (Raibert's neutral point).
- sim/gait_com.py: the CoM as a linear inverted pendulum whose ZMP follows a continuous piecewise-linear reference
  through the footholds (constant over the stance sole, moving sole to sole in double support) under a DCM tracking
  law, the applied ZMP clipped into the support polygon (Kajita 2003; Englsberger 2014, 2015).
- sim/gait_swing.py: minimum-jerk swing feet.
- sim/gait_legs.py: leg IK (Pinocchio).

Each step is a double-support phase (both feet planted, the weight moves to the stance foot) followed by the swing.
A stance foot never moves from touchdown to lift-off. The pelvis is placed so that the whole-body CoM (legs, arms and
the racket, Pinocchio) lands on the pendulum's CoM: lateral sway towards the stance foot, and a small roll/pitch lean
into the CoM's acceleration. The pendulum assumes a constant CoM height, so the pelvis height is a smooth function of
the gait (bent knees for longer steps, a critically damped filter between speeds), capped where a leg could not reach
its foot; sim/feasibility.py checks the whole-body result.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np
import pinocchio as pin

from pipeline.frames import GRAVITY_MPS2, rot_z, wrap_angle
from pipeline.kinematics.g1 import G1Kinematics
from sim.feasibility import (FootGeometry, convex_hull, pinocchio_configuration, shrink_polygon, whole_body_model,
                             zmp_from_centroidal)  # fmt: skip
from sim.gait_com import LipmState, dcm_reference_xy
from sim.gait_footsteps import FootstepPlanner, other_side
from sim.gait_legs import BENT_KNEE_SEED, LEG_JOINT_NAMES, SIDES, LegIk, Side
from sim.gait_swing import FootState, foot_pose, minimum_jerk, swing_height

__all__ = ["BaseReference", "FootState", "GaitConfig", "GaitError", "GaitGenerator", "GaitState", "LEG_JOINT_NAMES",
           "SIDES", "minimum_jerk"]  # fmt: skip

Stance = Literal["double", "left", "right"]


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

    step_time_slow_s: step (half gait cycle, double support included) at rest speed [s]; unitree_rl_gym's G1 walking
        policy uses a 0.8 s gait period, i.e. 0.4 s steps
    step_time_fast_s: step duration at ``fast_speed_mps`` and above [s]; human running cadence is about 3 steps/s
        (Cavanagh & Kram 1989, Med. Sci. Sports Exerc. 21(4)), i.e. 0.33 s; 0.3 s
    fast_speed_mps: speed at which the step time reaches its fast value [m/s] (Unitree's G1 top speed, 2)
    min_step_time_s: the step time never goes below this, even when the step-length limit asks for it [s]
    double_support_fraction: part of each step with both feet planted [-]; human walking spends 2 x 10 % of the gait
        cycle, i.e. 20 % of each step, in double support (Perry & Burnfield, "Gait Analysis", 2nd ed. 2010)
    max_step_length_m: largest distance between successive footholds of opposite feet along the motion [m]
        (humans: step length about 0.45 body heights at fast walking; the G1 is 1.32 m tall: 0.6)
    max_lateral_step_m: largest sideways widening of the stance in one step [m]: the ankle roll's +/-0.26 rad range
        (Unitree's MJCF) keeps a flat foot only while the leg's abduction stays under about 15 deg
    stance_width_m: lateral distance between the ankles at rest [m]; None: the hips' spacing from the model
    min_foot_separation_m: the feet never come laterally closer than this (ankle to ankle) [m]
    max_step_yaw_rad: largest heading change of a foot in one step [rad] (hip yaw)
    swing_height_m: apex of the swing foot above the ground [m] (unitree_rl_gym's G1 feet_swing_height 0.08)
    leg_extension_max: fraction of the full hip-to-ankle length a leg may use [-] (0.98: a straight knee is a
        singularity of the leg)
    walking_reach_margin_m: the walking pelvis height lets a leg reach a foot this much further than half a step
        from under its hip [m] (the CoM is not exactly midway in double support)
    height_natural_freq_radps: natural frequency of the critically damped filter of the pelvis height [rad/s]
        (5: a 5 cm height change peaks at 1.8 m/s^2 vertically, the pendulum's constant-height assumption holds
        to 20 %)
    start_speed_mps: base speed above which the robot steps [m/s]
    start_shift_s: the first step's double support from standing: the ZMP moves over the first stance foot before
        the swing foot lifts [s]; human gait initiation takes 0.3-0.5 s to lift-off (Jian, Winter et al. 1993,
        "Trajectory of the body COG and COP during initiation and termination of gait", Gait & Posture 1(1))
    restep_position_m, restep_yaw_rad: standing still, a foot this far from its place under the base steps [m, rad]
    dcm_horizon_steps: footsteps in the DCM plan, the current one included [-] (each later step's influence
        shrinks by exp(-omega T) = 0.23 at 0.4 s)
    dcm_gain_per_s: DCM tracking gain k [1/s]: the DCM error decays as exp(-k t) (Englsberger 2015 Sec. IV; 5: a
        time constant of 0.2 s, half a step)
    zmp_inner_margin_m: the pendulum's ZMP is clipped into the support polygon shrunk by this much [m], leaving room
        for what the pendulum leaves out (swing-leg and arm momentum) inside the fall criterion's polygon
    max_dcm_error_m: the DCM is kept this close to its reference [m] (sim/gait_com.py LipmState.bound_error: a
        pattern that would diverge stays finite; the jump is judged by the fall monitor)
    zmp_feedback: the whole-body ZMP's deviation from the pendulum's (swing-leg, arm and trunk momentum, measured on
        the last configurations with Pinocchio's centroidal dynamics) is fed back into the pendulum: its ZMP is
        clipped so that pendulum ZMP + deviation stays in the support polygon (the multibody ZMP error correction of
        Kajita et al. 2003 Sec. IV, applied causally as a support constraint instead of a second preview pass); off:
        measured worse (docs/BENCHMARKS.md), the deviation (+/-20-40 cm at 1 m/s) exceeds what a 17 cm sole absorbs
    zmp_feedback_time_constant_s: first-order filter of that deviation [s] (finite differences at 1 kHz)
    com_slow_time_constant_s: the pelvis shift that puts the whole-body CoM on the pendulum's splits into a slow part
        (posture, arms, bent knees: low-pass of this time constant [s]), applied in full, and the fast rest (the swing
        leg's motion), applied with ``swing_compensation``
    swing_compensation: fraction of the swing leg's CoM motion the pelvis counters [-]. Countering it in full keeps
        the CoM on the pendulum but, done by the pelvis high above the ground, turns the leg's low horizontal force
        into a pitch moment about the CoM; not countering it leaves the leg's force in the CoM acceleration. The two
        ZMP terms have opposite signs; a fraction cancels them (0.5: of 0.5 / 0.7 / 1.0 the fewest whole-body ZMP
        samples outside the support at 1 m/s, docs/BENCHMARKS.md; the upper body as a reaction mass)
    tilt_gain: fraction of the lean angle atan(a / g) into the CoM acceleration the pelvis takes [-]; the policy
        holds the trunk nearly upright: 0.1 gives about 1 deg of roll and pitch in walking at 1 m/s (human pelvic
        obliquity is about +/-4 deg and tilt +/-2 deg, Perry & Burnfield 2010)
    tilt_time_constant_s: first-order lag of that lean [s] (the double-support time of a 0.4 s step)
    swing_knee_slack_m: in mid-swing the pelvis may be this much higher than the swing leg could reach with its
        foot on the ground [m] (the knee folds, the foot rises above its profile as needed)
    ik_max_iterations: Newton iterations per leg and update [-]
    ik_tolerance_m: a leg's IK stops below this pose error (position + 0.1 m x rotation) [m]
    """

    step_time_slow_s: float = 0.40
    step_time_fast_s: float = 0.30
    fast_speed_mps: float = 2.0
    min_step_time_s: float = 0.25
    double_support_fraction: float = 0.2
    max_step_length_m: float = 0.60
    max_lateral_step_m: float = 0.30
    stance_width_m: float | None = None
    min_foot_separation_m: float = 0.16
    max_step_yaw_rad: float = 0.8
    swing_height_m: float = 0.08
    leg_extension_max: float = 0.98
    walking_reach_margin_m: float = 0.03
    height_natural_freq_radps: float = 5.0
    start_speed_mps: float = 0.05
    start_shift_s: float = 0.35
    restep_position_m: float = 0.04
    restep_yaw_rad: float = 0.15
    dcm_horizon_steps: int = 4
    dcm_gain_per_s: float = 5.0
    zmp_inner_margin_m: float = 0.01
    max_dcm_error_m: float = 0.15
    zmp_feedback: bool = False
    zmp_feedback_time_constant_s: float = 0.01
    com_slow_time_constant_s: float = 0.4
    swing_compensation: float = 0.5
    tilt_gain: float = 0.1
    tilt_time_constant_s: float = 0.08
    swing_knee_slack_m: float = 0.03
    ik_max_iterations: int = 8
    ik_tolerance_m: float = 1e-7

    def __post_init__(self) -> None:
        if not 0.0 <= self.double_support_fraction < 0.8:
            raise GaitError(f"double_support_fraction must be in [0, 0.8), got {self.double_support_fraction}")
        positive = ("step_time_slow_s", "step_time_fast_s", "min_step_time_s", "max_step_length_m", "start_shift_s",
                    "height_natural_freq_radps", "dcm_gain_per_s", "tilt_time_constant_s")  # fmt: skip
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise GaitError(f"{name} must be positive, got {getattr(self, name)}")


class GaitState(NamedTuple):
    """What ``GaitGenerator.update`` returns.

    t_s: time [s]
    q_legs: the 12 leg joints (LEG_JOINT_NAMES order: left hip pitch .. ankle roll, then right) [rad]
    T_world_pelvis: realised pelvis pose (4, 4)
    T_world_left_foot, T_world_right_foot: ankle-roll link poses (4, 4)
    stance: which feet are planted: "double", or the planted foot in single support
    swing_phase: progress of the current swing in [0, 1] (0 while both feet are planted) [-]
    p_world_com: pendulum centre of mass (3,) [m]
    p_world_zmp: pendulum zero-moment point on the ground (2,) [m]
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


class GaitGenerator:
    """Footsteps, LIPM/DCM CoM, swing feet and leg IK for Unitree's G1 (see the module docstring)."""

    def __init__(self, kin: G1Kinematics, config: GaitConfig | None = None, foot: FootGeometry | None = None) -> None:
        self.config = cfg = config or GaitConfig()
        self.foot = foot or FootGeometry()
        self.kin = kin
        self.legs = LegIk(kin, cfg.ik_max_iterations, cfg.ik_tolerance_m)
        self._q_lo, self._q_hi = self.legs._q_lo, self.legs._q_hi
        zero = kin.forward(np.zeros(29), frames=("left_hip_pitch_link", "left_ankle_roll_link"))
        p_hip, p_ankle = zero["left_hip_pitch_link"][:3, 3], zero["left_ankle_roll_link"][:3, 3]
        self.leg_length_m = float(np.linalg.norm(p_ankle - p_hip))  # hip pitch to ankle roll (0.656 m)
        self._hip_z = float(-p_hip[2])  # hip pitch joint below the pelvis origin [m]
        self._p_pelvis_hip = {s: p_hip * np.array([1.0, 1.0 if s == "left" else -1.0, 1.0]) for s in SIDES}
        self._hip_to_ankle_dy = float(abs(p_ankle[1] - p_hip[1]))
        self._p_pelvis_hip_f = {s: tuple(float(x) for x in self._p_pelvis_hip[s]) for s in SIDES}
        self.stance_width_m = cfg.stance_width_m if cfg.stance_width_m is not None else float(2 * abs(p_ankle[1]))
        q_ready = kin.ready_q()
        self._q_ready = q_ready.copy()  # the waist and arms a reset stands in (until update gives the current ones)
        self._q_body = q_ready.copy()
        self._wb_model = whole_body_model(kin)  # with the racket, for the CoM
        self._wb_data = self._wb_model.createData()
        self._p_pelvis_com = np.asarray(pin.centerOfMass(self._wb_model, self._wb_data, kin.to_pinocchio_q(q_ready))).copy()
        self._p_pelvis_com_f = tuple(float(x) for x in self._p_pelvis_com)
        # The Pinocchio configuration of the CoM correction, filled in place (base at the identity: pelvis frame).
        self._q_pin_com = kin.to_pinocchio_q(q_ready)
        self._iq_body = np.array([self.model.joints[self.model.getJointId(n)].idx_q for n in kin.joint_names])
        self._iq_legs = self._iq_body[self.legs.leg_idx]
        self.mass_kg = float(pin.computeTotalMass(self.model))
        self.mass_kg_whole = float(pin.computeTotalMass(self._wb_model))  # with the racket
        self.planner = FootstepPlanner(cfg, self._p_pelvis_com, float(self.foot.p_ankle_sole_centre[0]), self.stance_width_m)
        self._lipm = LipmState(np.zeros(2))
        self.reset(BaseReference(p_world_xy=np.zeros(2), yaw_rad=0.0))

    @property
    def model(self) -> pin.Model:
        return self.kin.model

    # --- geometry helpers ---------------------------------------------------------------------------
    def pelvis_height_cap_m(self, horizontal_offset_m: float = 0.0, lateral_extra_m: float = 0.0) -> float:
        """Highest pelvis [m] from which a leg reaches a flat foot offset horizontally from under its hip."""
        reach = self.config.leg_extension_max * self.leg_length_m
        dy = self._hip_to_ankle_dy + lateral_extra_m
        h2 = reach * reach - dy * dy - horizontal_offset_m * horizontal_offset_m
        return self.foot.sole_depth_m + self._hip_z + math.sqrt(max(h2, 0.0))

    def step_time_s(self, speed_mps: float) -> float:
        """Step duration [s] at a planar speed (sim/gait_footsteps.py)."""
        return self.planner.step_time_s(speed_mps)

    def walking_height_m(self, ref: BaseReference) -> float:
        """Pelvis height [m] the gait settles at under a reference: the reference's, lowered (knees bent) so that in
        double support a leg reaches a foot half a step (plus a margin) from under its hip."""
        vx, vy = float(ref.v_world_xy[0]), float(ref.v_world_xy[1])
        speed = math.sqrt(vx * vx + vy * vy)
        if speed <= self.config.start_speed_mps and not self._stepping:
            return min(ref.height_m, self.pelvis_height_cap_m())
        T = self.planner.step_time_s(speed)
        c, s = math.cos(ref.yaw_rad), math.sin(ref.yaw_rad)
        forward = min(abs(c * vx + s * vy) * T, self.config.max_step_length_m)  # the velocity in the base frame
        lateral = abs(c * vy - s * vx) * T
        cap = self.pelvis_height_cap_m(0.5 * forward + self.config.walking_reach_margin_m, 0.5 * lateral)
        return min(ref.height_m, cap)

    def apply_legs(self, q_joints: np.ndarray, q_legs: np.ndarray) -> np.ndarray:
        """A copy of the 29-vector with the 12 leg joints replaced."""
        return self.legs.apply(q_joints, q_legs)

    # --- lifecycle ----------------------------------------------------------------------------------
    def reset(self, base_ref: BaseReference, t_s: float = 0.0) -> None:
        """Stand with both feet planted under the base reference; forget all motion, the last trial's waist and arms
        included (the CoM correction below is settled with the ready posture, as in a new generator)."""
        p, yaw = self._check_ref(base_ref)
        self._q_body = self._q_ready.copy()
        self._feet = {s: FootState(self.planner.nominal_foot(s, p, yaw), yaw) for s in SIDES}
        self._t = t_s
        self._stepping = False
        self._swing: Side = "left"
        self._t0 = t_s
        self._T_ds = self.config.start_shift_s
        self._T_ss = self.config.step_time_slow_s
        self._lift = self._feet["left"]
        self._target = self._feet["left"]
        self._frozen = False
        self._p_ds_start = np.zeros(2)
        c = p + rot_z(yaw)[:2, :2] @ self._p_pelvis_com[:2]
        self._lipm.reset(c)
        self._xi_ref = c.copy()
        self._tilt = np.zeros(2)  # pitch, roll [rad]
        self._com_correction = np.zeros(2)
        self._zmp_deviation = np.zeros(2)
        self._t_correction = t_s
        self._corr_slow = np.zeros(2)
        self._corr_z = 0.0
        self._cz_slow = math.nan
        self._fd_prev: tuple[float, np.ndarray, np.ndarray | None] | None = None
        self._stepping = False
        self._z = self.walking_height_m(base_ref)
        self._vz = 0.0
        self._com_z = float(self._z + self._p_pelvis_com[2])
        self._q_legs = BENT_KNEE_SEED.copy()
        self._steps = 0
        self.dcm_bound_hits = 0  # steps where the DCM error had to be bounded (see LipmState.bound_error)
        self._footholds: tuple[tuple[Side, np.ndarray], ...] = ()
        self._hull_key: tuple | None = None  # the planted feet of the cached support polygon (_support_hull)
        self._planted_pose: dict[Side, tuple[FootState, np.ndarray]] = {}  # (foot, its ankle pose) per side
        for _ in range(5):
            feet = self._foot_poses(0.0)
            T_pelvis = self._pelvis_pose(base_ref, 0.0, feet)
            self._q_legs = self.legs.solve(T_pelvis, feet, self._q_legs)[0]
            self._correct_com(T_pelvis)

    # --- per step -----------------------------------------------------------------------------------
    def update(self, t_s: float, base_ref: BaseReference, q_joints: np.ndarray | None = None) -> GaitState:
        """Advance to time ``t_s`` [s] under the base reference and return the legs, pelvis and feet.

        q_joints: the current 29 joints (waist and arms matter, the legs are ignored), so that the pelvis is placed
            where the whole-body CoM, racket included, follows the pendulum; None: the last given (ready posture)
        """
        p, yaw = self._check_ref(base_ref)
        if q_joints is not None:
            q = np.asarray(q_joints, dtype=float)
            if q.shape != (29,) or not np.isfinite(q).all():
                raise GaitError(f"q_joints must be 29 finite joint values, got shape {q.shape}")
            self._q_body = q.copy()
        if t_s < self._t - 1e-12:
            raise GaitError(f"time must not go backwards: {t_s} after {self._t}")
        dt = t_s - self._t
        self._t = t_s
        v = np.asarray(base_ref.v_world_xy, dtype=float)
        speed = math.sqrt(float(v.dot(v)))  # np.linalg.norm's arithmetic
        self._schedule(t_s, base_ref, p, yaw, v, speed)
        phase = self._phase(t_s)
        if self._stepping and not self._frozen:
            T = self._T_ds + self._T_ss
            self._target = self.planner.foothold(self._swing, self._feet[other_side(self._swing)], p, yaw, v,
                                                 base_ref.yaw_rate_radps, max(self._t0 + T - t_s, 0.0), T)  # fmt: skip
            if phase >= 0.8:
                self._frozen = True
        self._advance_height(base_ref, dt)
        self._advance_com(t_s, dt, base_ref, p, yaw, v, speed)
        feet = self._foot_poses(phase)
        T_pelvis = self._pelvis_pose(base_ref, phase, feet)  # reads the feet before the swing foot's lift below
        self._lift_swing_foot(T_pelvis, feet)
        self._q_legs, ik_err = self.legs.solve(T_pelvis, feet, self._q_legs)
        self._correct_com(T_pelvis)
        stance: Stance = other_side(self._swing) if self._lifted(t_s) else "double"
        lipm = self._lipm
        com3 = np.array([lipm.c[0], lipm.c[1], self._com_z])
        return GaitState(t_s, self._q_legs.copy(), T_pelvis, feet["left"], feet["right"], stance, phase,
                         com3, lipm.p.copy(), lipm.xi.copy(), self._footholds, ik_err, self._steps)  # fmt: skip

    # --- step scheduling ----------------------------------------------------------------------------
    def _lifted(self, t_s: float) -> bool:
        """The swing foot is off the ground (single support)."""
        return self._stepping and t_s > self._t0 + self._T_ds

    def _phase(self, t_s: float) -> float:
        """Swing phase in [0, 1] (0 in double support)."""
        if not self._stepping:
            return 0.0
        return min(max((t_s - self._t0 - self._T_ds) / self._T_ss, 0.0), 1.0)

    def _schedule(self, t_s: float, ref: BaseReference, p: np.ndarray, yaw: float, v: np.ndarray, speed: float) -> None:
        while self._stepping and t_s >= self._t0 + self._T_ds + self._T_ss - 1e-12:
            self._feet[self._swing] = self._target  # touchdown: the foot is fixed from here on
            self._steps += 1
            t_land = self._t0 + self._T_ds + self._T_ss
            nxt = self.planner.needs_step(self._feet, p, yaw, speed, ref.yaw_rate_radps)
            if nxt is None:
                self._stepping = False
                break
            T = self.planner.step_time_s(speed)
            self._start_step(other_side(self._swing), t_land, self.config.double_support_fraction * T, T)
        if not self._stepping:
            side = self.planner.needs_step(self._feet, p, yaw, speed, ref.yaw_rate_radps)
            if side is not None:
                # The first step goes with the foot on the side of the motion (sideways: the leading foot).
                if speed > self.config.start_speed_mps:
                    lateral = float((rot_z(yaw)[:2, :2].T @ v)[1])
                    side = "left" if lateral > 0.02 else ("right" if lateral < -0.02 else side)
                T = self.planner.step_time_s(speed)
                self._start_step(side, t_s, self.config.start_shift_s, T)

    def _start_step(self, side: Side, t0: float, t_ds: float, T: float) -> None:
        """A step of ``side``: double support for t_ds, then the swing over the single-support part of T [s]."""
        self._stepping = True
        self._swing = side
        self._t0 = t0
        self._T_ds = t_ds
        self._T_ss = (1.0 - self.config.double_support_fraction) * T
        self._lift = self._feet[side]
        self._target = self._lift
        self._frozen = False
        self._p_ds_start = self._lipm.p.copy()  # the weight moves from where it is onto the stance foot

    # --- centre of mass -----------------------------------------------------------------------------
    def _omega(self) -> float:
        return math.sqrt(GRAVITY_MPS2 / max(self._z + self._p_pelvis_com[2], 0.2))

    def _support_hull(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The planted soles' convex hull and that hull shrunk by ``zmp_inner_margin_m``. A planted foot does not
        move until it lifts, so both are recomputed only when the planted feet change (touchdown, lift-off)."""
        lifted_side = self._swing if self._lifted(t_s) else None
        # The FootStates themselves (replaced at touchdown, never changed; the cache holds them, so no id is reused).
        left, right = self._feet["left"], self._feet["right"]
        cached = self._hull_key
        if cached is None or cached[0] != lifted_side or cached[1] is not left or cached[2] is not right:
            key = (lifted_side, left, right)
            planted = [foot_pose(self._feet[s], self.foot.sole_depth_m) for s in SIDES if s != lifted_side]
            pts = np.concatenate([self.foot.contact_points_world(T) for T in planted])
            hull = convex_hull(pts[:, :2])
            shrunk = shrink_polygon(hull, self.config.zmp_inner_margin_m) if len(hull) >= 3 else hull.copy()
            hull.flags.writeable = shrunk.flags.writeable = False  # cached: queried every step (feasibility._edges)
            self._hull_key, self._hull, self._hull_shrunk = key, hull, shrunk
        return self._hull, self._hull_shrunk

    def _zmp_plan(self, t_s: float, ref: BaseReference, p: np.ndarray, yaw: float, v: np.ndarray,
                  speed: float) -> tuple[list, tuple[float, float], list]:  # fmt: skip
        """ZMP segments (ax, ay, bx, by, tau) [m, s] from now through the planned footholds, the DCM at the plan's end
        (x, y) [m], and the footholds (Englsberger 2014). Planar vectors as floats: this runs at every gait step."""
        cfg = self.config
        stance = self._feet[other_side(self._swing)]
        rx, ry = self.planner.sole_centre_xy(stance)
        t_ds_end = self._t0 + self._T_ds
        t_end = t_ds_end + self._T_ss
        segments = []
        if t_s < t_ds_end:
            s = (t_s - self._t0) / max(self._T_ds, 1e-9)
            sx, sy = float(self._p_ds_start[0]), float(self._p_ds_start[1])
            segments.append((sx + s * (rx - sx), sy + s * (ry - sy), rx, ry, t_ds_end - t_s))
            segments.append((rx, ry, rx, ry, self._T_ss))
        else:
            segments.append((rx, ry, rx, ry, max(t_end - t_s, 0.0)))
        T = self.planner.step_time_s(speed)
        t_ds, t_ss = cfg.double_support_fraction * T, (1.0 - cfg.double_support_fraction) * T
        prev, foot, side = (rx, ry), self._target, self._swing
        depth = self.foot.sole_depth_m
        footholds = [(side, np.array([foot.p_xy[0], foot.p_xy[1], depth]))]
        soles = [(rx, ry)]
        remaining = max(t_end - t_s, 0.0)
        for j in range(cfg.dcm_horizon_steps - 1):
            if j > 0:
                side = other_side(side)
                remaining += T
                foot = self.planner.foothold(side, foot, p, yaw, v, ref.yaw_rate_radps, remaining, T)
                footholds.append((side, np.array([foot.p_xy[0], foot.p_xy[1], depth])))
            r = self.planner.sole_centre_xy(foot)
            segments += [(prev[0], prev[1], r[0], r[1], t_ds), (r[0], r[1], r[0], r[1], t_ss)]
            soles.append(r)
            prev = r
        xi_end = (0.5 * (soles[-1][0] + soles[-2][0]), 0.5 * (soles[-1][1] + soles[-2][1]))
        return segments, xi_end, footholds

    def _advance_com(self, t_s: float, dt: float, ref: BaseReference, p: np.ndarray, yaw: float, v: np.ndarray,
                     speed: float) -> None:  # fmt: skip
        """DCM reference of the plan (or, standing, the CoM over the base), the tracking ZMP clipped into the support,
        and the pendulum advanced with it."""
        cfg = self.config
        omega = self._omega()
        if self._stepping:
            segments, xi_end, footholds = self._zmp_plan(t_s, ref, p, yaw, v, speed)
            xi_ref = np.array(dcm_reference_xy(segments, xi_end, omega))
            p_ref = segments[0][:2]
            self._footholds = tuple(footholds)
        else:
            p_ref = xi_ref = p + rot_z(yaw)[:2, :2] @ self._p_pelvis_com[:2]
            self._footholds = ()
        self._xi_ref = xi_ref
        hull, shrunk = self._support_hull(t_s)
        if cfg.zmp_feedback:
            zmp = self._lipm.control(p_ref, xi_ref, omega, cfg.dcm_gain_per_s, hull - self._zmp_deviation, cfg.zmp_inner_margin_m)
        else:
            zmp = self._lipm.control_in(p_ref, xi_ref, omega, cfg.dcm_gain_per_s, shrunk)
        self._lipm.advance(zmp, omega, dt)
        if self._lipm.bound_error(xi_ref, cfg.max_dcm_error_m):
            self.dcm_bound_hits += 1
        if dt > 0.0:
            ax, ay = self._lipm.acceleration(omega).tolist()
            c, s = math.cos(yaw), math.sin(yaw)
            lean_pitch = math.atan((c * ax + s * ay) / GRAVITY_MPS2) * cfg.tilt_gain  # acceleration in the base frame
            lean_roll = -math.atan((c * ay - s * ax) / GRAVITY_MPS2) * cfg.tilt_gain
            alpha = 1.0 - math.exp(-dt / cfg.tilt_time_constant_s)
            pitch, roll = self._tilt.tolist()
            self._tilt = np.array([pitch + alpha * (lean_pitch - pitch), roll + alpha * (lean_roll - roll)])

    def _advance_height(self, ref: BaseReference, dt: float) -> None:
        """Critically damped filter of the pelvis height towards the walking height (exact for a held target)."""
        if dt <= 0.0:
            return
        w = self.config.height_natural_freq_radps
        target = self.walking_height_m(ref)
        if self._stepping:
            target = min(target, self._touchdown_height_m(ref))
        x0, v0 = self._z - target, self._vz
        e = math.exp(-w * dt)
        self._z = target + (x0 + (v0 + w * x0) * dt) * e
        self._vz = (v0 - w * (v0 + w * x0) * dt) * e

    def _touchdown_height_m(self, ref: BaseReference) -> float:
        """Highest pelvis from which, at this step's touchdown, both legs reach their feet (the landing foot and the
        one behind), with the hips where the pendulum's CoM will be then (c + c_dot t) [m]."""
        omega = self._omega()
        remaining = max(self._t0 + self._T_ds + self._T_ss - self._t, 0.0)
        (c0, c1), (x0, x1) = self._lipm.c.tolist(), self._lipm.xi.tolist()
        c, s = math.cos(ref.yaw_rad), math.sin(ref.yaw_rad)
        mx, my, _ = self._p_pelvis_com_f
        px = c0 + omega * (x0 - c0) * remaining - (c * mx - s * my) + float(self._com_correction[0])
        py = c1 + omega * (x1 - c1) * remaining - (s * mx + c * my) + float(self._com_correction[1])
        margin = self.config.walking_reach_margin_m
        heights = []
        for side, foot in ((self._swing, self._target), (other_side(self._swing), self._feet[other_side(self._swing)])):
            hx, hy, _ = self._p_pelvis_hip_f[side]
            dx = px + (c * hx - s * hy) - float(foot.p_xy[0])
            dy = py + (s * hx + c * hy) - float(foot.p_xy[1])
            heights.append(self.pelvis_height_cap_m(math.sqrt(dx * dx + dy * dy) + margin) + 0.0)
        return min(heights)

    def _correct_com(self, T_world_pelvis: np.ndarray) -> None:
        """Shift the pelvis by the gap between the pendulum's CoM and the whole-body CoM (racket included) of this
        step's configuration; the next step's pelvis uses it (a one-step lag of a slowly varying shift)."""
        q_pin = self._q_pin_com
        q_pin[self._iq_body] = self._q_body  # both checked finite (update, LegIk.solve)
        q_pin[self._iq_legs] = self._q_legs
        c_pelvis = np.asarray(pin.centerOfMass(self._wb_model, self._wb_data, q_pin))
        c_world = T_world_pelvis[:3, :3] @ c_pelvis + T_world_pelvis[:3, 3]
        dt = self._t - self._t_correction
        self._t_correction = self._t
        tc = self.config.com_slow_time_constant_s
        alpha = 1.0 if dt <= 0.0 else 1.0 - math.exp(-dt / tc)
        k = self.config.swing_compensation
        (c0, c1), (k0, k1), (s0, s1) = self._lipm.c.tolist(), self._com_correction.tolist(), self._corr_slow.tolist()
        n0 = k0 + (c0 - float(c_world[0]))  # puts the whole-body CoM on the pendulum's
        n1 = k1 + (c1 - float(c_world[1]))
        s0, s1 = s0 + alpha * (n0 - s0), s1 + alpha * (n1 - s1)
        self._corr_slow = np.array([s0, s1])
        r0, r1 = s0 + k * (n0 - s0), s1 + k * (n1 - s1)
        n = math.sqrt(r0 * r0 + r1 * r1)
        self._com_correction = np.array([r0, r1]) if n < 0.1 else np.array([r0 * (0.1 / n), r1 * (0.1 / n)])
        self._com_z = float(c_world[2])
        # Vertically the pendulum holds the CoM height: the pelvis counters the fast part (the swing leg lifting and
        # lowering) in full; a vertical pelvis motion adds no moment about the CoM.
        cz_rel = self._com_z - float(T_world_pelvis[2, 3])  # CoM above the pelvis: set by the legs' posture
        if math.isnan(self._cz_slow):
            self._cz_slow = cz_rel
        self._cz_slow = self._cz_slow + alpha * (cz_rel - self._cz_slow)
        self._corr_z = min(max(self._cz_slow - cz_rel, -0.03), 0.03)
        if self.config.zmp_feedback:
            self._measure_zmp_deviation(T_world_pelvis)

    def _measure_zmp_deviation(self, T_world_pelvis: np.ndarray) -> None:
        """Whole-body ZMP (finite-difference velocities and accelerations of the last three configurations) minus the
        pendulum's, filtered: what the pendulum leaves out."""
        q = pinocchio_configuration(self.kin, T_world_pelvis, self.apply_legs(self._q_body, self._q_legs))
        prev = self._fd_prev
        if prev is None or self._t <= prev[0]:
            if prev is None:
                self._fd_prev = (self._t, q, None)
            return
        dt = self._t - prev[0]
        v = pin.difference(self._wb_model, prev[1], q) / dt
        self._fd_prev = (self._t, q, v)
        if prev[2] is None:
            return
        a = (v - prev[2]) / dt
        pin.computeCentroidalMomentumTimeVariation(self._wb_model, self._wb_data, q, v, a)
        dhg = self._wb_data.dhg
        mass = self.mass_kg_whole
        zmp = zmp_from_centroidal(self._wb_data.com[0], np.asarray(dhg.linear) / mass, np.asarray(dhg.angular), mass)
        if not np.isfinite(zmp).all():
            return
        dev = zmp - self._lipm.p
        n = float(np.linalg.norm(dev))
        if n > 0.3:  # a transient (support exchange, replanning): bounded
            dev *= 0.3 / n
        alpha = 1.0 - math.exp(-dt / self.config.zmp_feedback_time_constant_s)
        self._zmp_deviation = self._zmp_deviation + alpha * (dev - self._zmp_deviation)

    # --- pelvis and feet ----------------------------------------------------------------------------
    def _pelvis_pose(self, ref: BaseReference, phase: float, feet: dict[Side, np.ndarray] | None = None) -> np.ndarray:
        """Pelvis on the pendulum's CoM (corrected so the whole-body CoM lands there), leaning into its acceleration,
        at the filtered walking height unless a leg could not reach its foot from there. ``feet``: this step's
        ``_foot_poses(phase)`` when the caller has them."""
        pitch, roll = self._tilt.tolist()
        # rot_z(yaw) @ rot_y(pitch) @ rot_x(roll), multiplied out
        cy, sy = math.cos(ref.yaw_rad), math.sin(ref.yaw_rad)
        cp, sp = math.cos(pitch), math.sin(pitch)
        cr, sr = math.cos(roll), math.sin(roll)
        r00, r01, r02 = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
        r10, r11, r12 = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
        r20, r21, r22 = -sp, cp * sr, cp * cr
        cx, cy, cz = self._p_pelvis_com_f
        px = float(self._lipm.c[0]) - (r00 * cx + r01 * cy + r02 * cz) + float(self._com_correction[0])
        py = float(self._lipm.c[1]) - (r10 * cx + r11 * cy + r12 * cz) + float(self._com_correction[1])
        if feet is None:
            feet = self._foot_poses(phase)
        # A leg reaches at most leg_extension_max of its length; the swing leg's bound is relaxed by up to
        # swing_knee_slack_m in mid-swing. A soft minimum (scale 1 cm, below the true minimum) keeps the height smooth.
        reach = self.config.leg_extension_max * self.leg_length_m
        terms = [self._z + self._corr_z]
        lifted = self._lifted(self._t)
        for side in SIDES:
            hx, hy, hz = self._p_pelvis_hip_f[side]
            foot = feet[side]
            dx = px + (r00 * hx + r01 * hy + r02 * hz) - float(foot[0, 3])
            dy = py + (r10 * hx + r11 * hy + r12 * hz) - float(foot[1, 3])
            h = self.foot.sole_depth_m - (r20 * hx + r21 * hy + r22 * hz) + math.sqrt(max(reach * reach - (dx * dx + dy * dy), 0.0))
            if lifted and side == self._swing:
                h += self.config.swing_knee_slack_m * 4.0 * min(phase, 1.0 - phase) ** 2
            terms.append(h)
        k = 0.01
        m = min(terms)
        z = m - k * math.log(sum(math.exp(-(t - m) / k) for t in terms))
        return np.array([[r00, r01, r02, px], [r10, r11, r12, py], [r20, r21, r22, z], [0.0, 0.0, 0.0, 1.0]])

    def _lift_swing_foot(self, T_world_pelvis: np.ndarray, feet: dict[Side, np.ndarray]) -> None:
        """Raise the swing foot above its profile where the pelvis is too high for the leg to reach it lower."""
        if not self._lifted(self._t):
            return
        foot = feet[self._swing]
        p_hip = T_world_pelvis[:3, :3] @ self._p_pelvis_hip[self._swing] + T_world_pelvis[:3, 3]
        d_xy = p_hip[:2] - foot[:2, 3]
        reach = self.config.leg_extension_max * self.leg_length_m
        foot[2, 3] = max(foot[2, 3], p_hip[2] - math.sqrt(max(reach * reach - float(d_xy @ d_xy), 0.0)))

    def _swing_foot_pose(self, phase: float) -> np.ndarray:
        """sim.gait_swing.swing_foot_pose of this step's lift-off and foothold, on floats (500 Hz)."""
        lift, target = self._lift, self._target
        s = minimum_jerk(phase)
        lx, ly = float(lift.p_xy[0]), float(lift.p_xy[1])
        x, y = lx + s * (float(target.p_xy[0]) - lx), ly + s * (float(target.p_xy[1]) - ly)
        yaw = lift.yaw + s * wrap_angle(target.yaw - lift.yaw)
        c, sn = math.cos(yaw), math.sin(yaw)
        z = self.foot.sole_depth_m + swing_height(phase, self.config.swing_height_m)
        return np.array([[c, -sn, 0.0, x], [sn, c, 0.0, y], [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]])

    def _foot_poses(self, phase: float) -> dict[Side, np.ndarray]:
        """Ankle poses (4, 4) of both feet (fresh arrays): the swing foot on its path, a planted foot where it is (its
        pose is computed once per foothold and copied)."""
        poses = {}
        lifted = self._stepping and self._lifted(self._t)
        for side in SIDES:
            if lifted and side == self._swing:
                poses[side] = self._swing_foot_pose(phase)
            else:
                foot = self._feet[side]
                cached = self._planted_pose.get(side)
                if cached is None or cached[0] is not foot:  # FootStates are replaced, never changed, at touchdown
                    cached = (foot, foot_pose(foot, self.foot.sole_depth_m))
                    self._planted_pose[side] = cached
                poses[side] = cached[1].copy()
        return poses

    @staticmethod
    def _check_ref(ref: BaseReference) -> tuple[np.ndarray, float]:
        p = np.asarray(ref.p_world_xy, dtype=float).reshape(-1)
        v = np.asarray(ref.v_world_xy, dtype=float).reshape(-1)
        if p.shape != (2,) or v.shape != (2,) or not all(
            math.isfinite(x) for x in (p[0], p[1], v[0], v[1], ref.yaw_rad, ref.height_m, ref.yaw_rate_radps)
        ):
            raise GaitError(f"base reference must be finite with 2-vectors for position and velocity, got {ref!r}")
        if not 0.2 <= ref.height_m <= 1.0:
            raise GaitError(f"base reference height {ref.height_m} m is outside [0.2, 1.0] m")
        return p, float(ref.yaw_rad)
