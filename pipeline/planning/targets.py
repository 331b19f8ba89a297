"""Task-space targets (paper V-C): the plan and swing phase become u_plan = (T_head, T_wrist^L, T_wrist^R, h_base, u_nav).

Right (racket) wrist: SONIC's right VR point follows keyframes in the pelvis frame:

    ready --(APPROACH: contact pose turned by the torso's ball-looking yaw)
          --(COCK, minimum-jerk torso turn)--> cock
          --(rotation about the waist-yaw axis, cubic ease-in)--> contact at t_hit
          --(rotation about the waist-yaw axis, cubic ease-out)--> follow at the end of FOLLOW_THROUGH
          --(RECOVER, minimum-jerk geodesic)--> ready

The contact keyframe puts the racket's string-bed centre on p_hit with the face normal on
the impact model's n and the shaft along the contact template's shaft direction. Cock and
follow are the contact pose turned rigidly about the vertical waist-yaw axis by -theta_b and
+theta_f: the stroke is a torso rotation that carries a fixed arm, so the weak wrist
(5 N m) and the 25 N m shoulder only hold the posture while the 88 N m waist yaw drives the
racket. With r the horizontal distance of the string-bed centre from the axis, the racket
speed V at contact needs a waist rate V / r; a constant-acceleration stroke over the forward
swing time T turns theta_b = V T / (2 r) (clipped to a range; the cubic end slope
k = V T / (r theta_b) <= 3 keeps it monotone), and the racket then moves horizontally along
z x (p_centre - p_axis), the swing direction the planner solves the impact for. The head
(torso) target turns with the stroke (its yaw is the stroke angle, blended in over the
backswing and out over the recovery) and so does the left-wrist support pose, so the
whole-body controller realises the stroke with the waist. Outside the swing the head
target turns its forward axis towards the ball within yaw / pitch limits. Ready and the
left-wrist support pose are the VR points of the kinematics' READY_ARM_POSTURE.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from pipeline.frames import invert_transform, make_transform, quat_wxyz_to_matrix, rot_z, wrap_angle, yaw_of_matrix
from pipeline.planning.base_motion import BaseMotionLimits, BasePose, predict_pursuit, reachable_pose
from pipeline.planning.command import LocomotionMode, NavCommand, TaskSpaceCommand
from pipeline.planning.command import mode_for_speed as command_mode_for_speed
from pipeline.planning.intercept import NOMINAL_PELVIS_HEIGHT_M, RACKET_CENTRE_IN_WRIST_M, InterceptPlan
from pipeline.planning.swing import SwingConfig, SwingPhase, SwingStatus

SONIC_RIGHT_WRIST_OFFSET_M = (0.18, 0.025, 0.0)
# SONIC's speed bands [m/s] (SONIC_INTERFACE.md): slow walk to 0.8, walk to 2.5, run above.


@dataclass(frozen=True, kw_only=True)
class TargetConfig:
    """Task-space target generation parameters (poses are SONIC VR points in the pelvis frame).

    p_pelvis_ready_m / q_pelvis_ready_wxyz: right wrist ready pose [m, -] (READY_ARM_POSTURE FK)
    p_pelvis_left_support_m / q_pelvis_left_support_wxyz: left wrist support pose [m, -]
    p_pelvis_head_m: head point, torso_link + (0, 0, 0.35) at zero waist [m]
    p_pelvis_torso_m: torso_link origin, the head target's pivot [m]
    head_yaw_limit_rad / head_pitch_limit_rad: head (torso) orientation limits [rad]
    racket_centre_in_wrist_m: string-bed centre in right_wrist_yaw_link [m]
    face_axis_wrist / shaft_axis_wrist: racket face normal and shaft in the wrist frame [-]
    shaft_heading_frame: preferred shaft direction at contact in the base heading frame [-]
        (from CONTACT_ARM_POSTURE: pointing to the robot's right)
    backswing_range_rad / follow_range_rad: (min, max) stroke angles before / after contact about the
        waist-yaw axis [rad]
    p_pelvis_swing_axis_m: a point of the vertical stroke axis (the waist-yaw joint) [m]
    arrive_tolerance_m / yaw_tolerance_rad: nav stops inside these [m, rad]
    turn_speed_mps: speed sent with SLOW_WALK while only turning in place [m/s]
    limits: speed and acceleration saturation of u_nav; swing: template timing (shared with swing.py)
    compliance: VR compliance for left arm, right arm, head [-]
    approach_turn_rad: the early part of the backswing taken in APPROACH (a player's unit turn): the torso
        and the racket turn back by this much (at most the full backswing) while the base runs, the head
        keeps its pitch on the ball, so that a late commit has less backswing left; it stays well inside
        the camera's half field of view, so the ball stays in sight [rad]. 0.4 (80 paired noisy trials, seeds
        0 / 1, against none: hit 92.5 / 96.2 -> 96.2 / 96.2 %, return 88.8 / 80.0 -> 85.0 / 87.5 %; 0.6: hit
        96.2 / 96.2 %, return 86.2 / 81.2 %)
    stroke_on_predicted_base: the stroke's keyframes are placed, relative to the pelvis, where they must be
        relative to the pelvis *at contact*: the pose the base reaches by t_hit (base_motion.reachable_pose from
        its commanded velocity), so that the racket rides with a base still closing in and the arm holds its
        stroke posture. Off, they are anchored in the world from the current pelvis: with the base 1 m short
        at the commit, the wrist target lay 1.3 m ahead of the pelvis, the arm IK stretched for it through
        the backswing and missed it by 0.3-0.8 m (frame hits, face errors). The stroke is then shaped for the
        planned racket speed less the base's speed along the swing, which the racket gets by riding with it
        (80 paired noisy trials, seeds 0 / 1: hit 96.2 / 96.2 -> 96.2 / 98.8 %, return 85.0 / 87.5 -> 85.0 /
        91.2 %; without the speed correction the returns fell to 83.8 / 83.8 %: balls went long) [-]
    tracking_lead_s: the right-wrist swing is previewed by this much: the target sent at t is the
        keyframe pose for t + tracking_lead_s, so that the whole-body controller's command-to-motion
        delay (message latency, IK/policy period, servo lag) puts the racket there at that time [s]
    stroke_speed_gain: the stroke is shaped for this multiple of the plan's racket speed [-]: the
        whole-body controller realises a fast stroke short of its keyframes (lag under torque limits), so
        the contact speed it reaches is a fraction of the commanded one; the gain is that fraction's inverse
        (the simulator's stand-in reached a median 0.82 of the plan over 80 noisy trials, 0.99 with 1.2)
    predict_base_pursuit: the pelvis at contact is predicted by base_motion.predict_pursuit (nav_command's law
        through the latency and the acceleration limit) instead of reachable_pose, which puts a feasible move
        exactly on its target: a base running at its target too fast to stop there overshoots it, and a stroke
        placed for the target then asks the arm for the overshoot (0.25 m past the target left the racket 0.1 m
        short of the ball and high, into the net) [-]
    brake_for_latency: nav_command brakes on the distance left after the command latency at the base's measured
        speed towards the goal: a command takes effect that much later, so braking on the distance now ran the
        base v * latency (0.15 m at 2.5 m/s) past the goal. Both together, 80 paired noisy trials on seeds 0 / 1
        / 2 / 3: hit 97.5 / 98.8 / 96.2 / 98.8 -> 98.8 / 98.8 / 100 / 100 %, return 87.5 / 91.2 / 92.5 / 88.8 ->
        96.2 / 95.0 / 96.2 / 91.2 %; on seed 0 the braking alone gave 93.8 %, the prediction alone 88.8 %; the
        stroke's speed correction from the velocity predicted at contact instead of the current one: no change) [-]
    measured_base_velocity: the stroke's base prediction starts from the measured base velocity
        (compute_task_command's v_world_base_xy) rather than the previous command's [-]
    p_world_ready_xy / ready_yaw_rad: where the base waits for a ball in READY (a player's ready
        position; None: stay where it is) [m, rad]. With a forehand-only swing the racket contact sits
        to the robot's right, so the position that centres the reachable band on the court is left of
        the centre mark. The base goes there only while no ball is tracked.
    """

    p_pelvis_ready_m: tuple[float, float, float] = (0.4506, -0.2580, 0.1110)
    q_pelvis_ready_wxyz: tuple[float, float, float, float] = (0.9692, -0.2364, 0.0425, -0.0543)
    p_pelvis_left_support_m: tuple[float, float, float] = (0.1326, 0.2519, -0.2109)
    q_pelvis_left_support_wxyz: tuple[float, float, float, float] = (0.8460, 0.1051, 0.5183, 0.0677)
    p_pelvis_head_m: tuple[float, float, float] = (-0.0039635, 0.0, 0.404)
    p_pelvis_torso_m: tuple[float, float, float] = (-0.0039635, 0.0, 0.054)
    head_yaw_limit_rad: float = 0.6
    head_pitch_limit_rad: float = 0.45
    racket_centre_in_wrist_m: tuple[float, float, float] = RACKET_CENTRE_IN_WRIST_M
    face_axis_wrist: tuple[float, float, float] = (0.0, 1.0, 0.0)
    shaft_axis_wrist: tuple[float, float, float] = (1.0, 0.0, 0.0)
    shaft_heading_frame: tuple[float, float, float] = (0.027, -0.995, -0.092)
    backswing_range_rad: tuple[float, float] = (0.25, 1.1)
    follow_range_rad: tuple[float, float] = (0.25, 1.5)
    p_pelvis_swing_axis_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    arrive_tolerance_m: float = 0.05
    yaw_tolerance_rad: float = 0.08
    turn_speed_mps: float = 0.1
    limits: BaseMotionLimits = field(default_factory=BaseMotionLimits)
    swing: SwingConfig = field(default_factory=SwingConfig)
    compliance: tuple[float, float, float] = (0.5, 0.5, 0.0)
    approach_turn_rad: float = 0.4
    stroke_on_predicted_base: bool = True
    tracking_lead_s: float = 0.06
    stroke_speed_gain: float = 1.2
    predict_base_pursuit: bool = True
    brake_for_latency: bool = True
    measured_base_velocity: bool = True
    p_world_ready_xy: tuple[float, float] | None = (0.0, 0.6)
    ready_yaw_rad: float = 0.0


def _se3(T: np.ndarray) -> pin.SE3:
    return pin.SE3(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def interpolate_pose(T_a: np.ndarray, T_b: np.ndarray, s: float) -> np.ndarray:
    """Pose (4, 4) a fraction s in [0, 1] along the SE(3) geodesic from T_a to T_b (pin.SE3.Interpolate)."""
    s = min(max(float(s), 0.0), 1.0)
    return pin.SE3.Interpolate(_se3(T_a), _se3(T_b), s).homogeneous


def minimum_jerk(tau: float) -> float:
    """10 t^3 - 15 t^4 + 6 t^5: rest-to-rest time scaling on [0, 1]."""
    t = min(max(tau, 0.0), 1.0)
    return t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)


def ease_in(tau: float, slope: float) -> float:
    """Cubic on [0, 1] with s(0) = 0, s'(0) = 0, s(1) = 1, s'(1) = slope (slope 2 gives tau^2)."""
    t = min(max(tau, 0.0), 1.0)
    return (3.0 - slope) * t * t + (slope - 2.0) * t * t * t


def ease_out(tau: float, slope: float) -> float:
    """Cubic on [0, 1] with s(0) = 0, s'(0) = slope, s(1) = 1, s'(1) = 0."""
    return 1.0 - ease_in(1.0 - tau, slope)


def _frac(t: float, t0: float, t1: float) -> float:
    return 1.0 if t1 <= t0 else min(max((t - t0) / (t1 - t0), 0.0), 1.0)


def swing_tangent_pelvis(p_pelvis_centre: np.ndarray, p_pelvis_axis: np.ndarray) -> np.ndarray:
    """Unit horizontal direction (3,) of a racket point turning positively about the vertical axis through p_axis."""
    r = np.asarray(p_pelvis_centre, dtype=float)[:2] - np.asarray(p_pelvis_axis, dtype=float)[:2]
    t = np.array([-r[1], r[0], 0.0])
    return t / max(float(np.linalg.norm(t)), 1e-9)


class SwingKeyframes:
    """The right-wrist keyframe poses (4, 4), pelvis frame, for one plan and pelvis pose, and the stroke angles."""

    def __init__(
        self, plan: InterceptPlan, T_pelvis_world: np.ndarray, config: TargetConfig, base_speed_along_mps: float = 0.0
    ) -> None:
        """base_speed_along_mps: the base's speed along the plan's swing direction at contact [m/s]; a stroke that
        rides with the base gets it for free, so the stroke itself is shaped for that much less (at least half)."""
        R_pw = T_pelvis_world[:3, :3]
        n = R_pw @ plan.n_world_racket
        shaft = R_pw @ (rot_z(plan.psi_des_rad) @ np.asarray(config.shaft_heading_frame))
        # Racket-centre frame in wrist axes: face axis -> n, shaft axis -> shaft made orthogonal to n.
        shaft = shaft - (shaft @ n) * n
        shaft /= np.linalg.norm(shaft)
        face_w, shaft_w = np.asarray(config.face_axis_wrist), np.asarray(config.shaft_axis_wrist)
        third_w = np.cross(shaft_w, face_w)
        R_pelvis_wrist = np.column_stack([shaft, n, np.cross(shaft, n)]) @ np.column_stack([shaft_w, face_w, third_w]).T
        p_centre = T_pelvis_world[:3, :3] @ plan.p_world_hit + T_pelvis_world[:3, 3]
        p_vr_from_centre = np.asarray(SONIC_RIGHT_WRIST_OFFSET_M) - np.asarray(config.racket_centre_in_wrist_m)
        self.contact = make_transform(R_pelvis_wrist, p_centre + R_pelvis_wrist @ p_vr_from_centre)
        self.p_axis = np.asarray(config.p_pelvis_swing_axis_m, dtype=float)
        self.radius_m = max(float(np.hypot(*(p_centre[:2] - self.p_axis[:2]))), 0.2)
        self.tangent = swing_tangent_pelvis(p_centre, self.p_axis)
        speed = config.stroke_speed_gain * (plan.racket_speed_mps if np.isfinite(plan.racket_speed_mps) else 0.0)
        speed = max(speed - float(base_speed_along_mps), 0.5 * speed)
        sw = config.swing
        t_in, t_out = sw.forward_swing_s, sw.forward_swing_s + sw.follow_through_s
        rate = speed / self.radius_m  # waist rate at contact [rad/s]
        self.theta_back = float(np.clip(0.5 * rate * t_in, *config.backswing_range_rad))
        self.theta_follow = float(np.clip(0.5 * rate * t_out, *config.follow_range_rad))
        self.unit_turn = min(config.approach_turn_rad, self.theta_back)  # backswing taken early, in APPROACH
        # Normalised end slopes of the strokes that give speed V at contact (<= 3 keeps them monotone).
        self.slope_in = min(rate * t_in / self.theta_back, 3.0)
        self.slope_out = min(rate * t_out / self.theta_follow, 3.0)
        self.cock = self.turned(-self.theta_back)
        self.follow = self.turned(self.theta_follow)
        self.ready = make_transform(quat_wxyz_to_matrix(np.asarray(config.q_pelvis_ready_wxyz)), np.asarray(config.p_pelvis_ready_m))

    def turned(self, angle_rad: float, T: np.ndarray | None = None) -> np.ndarray:
        """A pose (default: the contact pose) turned rigidly by angle_rad about the vertical stroke axis."""
        return turn_about_axis(self.contact if T is None else T, angle_rad, self.p_axis)


def turn_about_axis(T: np.ndarray, angle_rad: float, p_axis: np.ndarray) -> np.ndarray:
    """T (4, 4) turned by angle_rad about the vertical axis through p_axis (3,)."""
    R = rot_z(angle_rad)
    A = make_transform(R, np.asarray(p_axis, dtype=float) - R @ np.asarray(p_axis, dtype=float))
    return A @ T


def pelvis_at_contact(
    plan: InterceptPlan, T_world_pelvis: np.ndarray, t_s: float, config: TargetConfig, v_world_xy: np.ndarray | None = None
) -> np.ndarray:
    """Predicted pelvis pose (4, 4) at the plan's contact, from the base's planar velocity v_world_xy (2,) [m/s]
    (None: from rest), at the current height and tilt; the current pose once t_hit has passed or the plan has
    no base target.

    With config.predict_base_pursuit the position is base_motion.predict_pursuit's (nav_command's law through
    the latency and the acceleration limit: a base too fast to stop at its target overshoots it), else
    base_motion.reachable_pose's (the target itself when the move is feasible). The heading is
    reachable_pose's in both."""
    T = np.asarray(T_world_pelvis, dtype=float)
    lead = float(plan.t_hit_s) - float(t_s)
    target = np.asarray(plan.p_world_base_des, dtype=float)[:2]
    if not (lead > 0.0 and np.all(np.isfinite(target)) and math.isfinite(plan.psi_des_rad)):
        return T
    pose = BasePose.from_transform(T)
    at = reachable_pose(pose, target, float(plan.psi_des_rad), lead, config.limits, v_world_xy)
    p_xy = np.array([at.x_m, at.y_m])
    if config.predict_base_pursuit:
        p_xy, _ = predict_pursuit(
            pose.p_world_xy, v_world_xy, target, lead, config.limits, config.arrive_tolerance_m, config.brake_for_latency
        )
    R = rot_z(wrap_angle(at.yaw_rad - pose.yaw_rad)) @ T[:3, :3]
    return make_transform(R, np.array([p_xy[0], p_xy[1], T[2, 3]]))


class StrokeTarget(NamedTuple):
    """Right VR wrist target (4, 4) and the stroke's torso yaw (None outside the swing) with its blend weight."""

    T_pelvis_right_wrist: np.ndarray
    yaw_rad: float | None
    blend: float


def stroke_target(
    status: SwingStatus, T_world_pelvis: np.ndarray, config: TargetConfig, *,
    approach_plan: InterceptPlan | None = None, look_yaw_rad: float = 0.0, v_world_base_xy: np.ndarray | None = None,
) -> StrokeTarget:
    """Right VR wrist target and torso (head) yaw of the stroke for the swing status (ready pose when idle).

    In APPROACH with a plan the arm takes its contact posture early (the contact pose turned by the torso's
    ball-looking yaw ``look_yaw_rad``), so that the backswing only turns the torso. With
    ``config.stroke_on_predicted_base`` the keyframes are placed for the pelvis pose predicted at contact
    (pelvis_at_contact, from the base velocity ``v_world_base_xy``)."""

    def keyframes(p: InterceptPlan) -> SwingKeyframes:
        if not config.stroke_on_predicted_base:
            return SwingKeyframes(p, invert_transform(T_world_pelvis), config)
        T = pelvis_at_contact(p, T_world_pelvis, status.t_s, config, v_world_base_xy)
        along = 0.0
        if v_world_base_xy is not None and np.all(np.isfinite(p.d_swing_world)):
            along = float(np.asarray(v_world_base_xy, dtype=float)[:2] @ np.asarray(p.d_swing_world, dtype=float)[:2])
        return SwingKeyframes(p, invert_transform(T), config, base_speed_along_mps=along)

    ready = make_transform(quat_wxyz_to_matrix(np.asarray(config.q_pelvis_ready_wxyz)), np.asarray(config.p_pelvis_ready_m))
    plan, tl, t = status.committed_plan, status.timeline, status.t_s
    if status.phase == SwingPhase.APPROACH and approach_plan is not None and approach_plan.valid:
        k = keyframes(approach_plan)
        if config.approach_turn_rad > 0.0:
            angle = look_yaw_rad - k.unit_turn
            return StrokeTarget(k.turned(angle), angle, 1.0)
        return StrokeTarget(k.turned(look_yaw_rad), None, 0.0)
    if plan is None or tl is None or not (status.phase.is_swinging or status.phase == SwingPhase.RECOVER):
        return StrokeTarget(ready, None, 0.0)
    k = keyframes(plan)
    t = t + config.tracking_lead_s
    if t < tl.t_cock_s:
        s = minimum_jerk(_frac(t, tl.t_start_s, tl.t_cock_s))
        angle = (1.0 - s) * (look_yaw_rad - k.unit_turn) - s * k.theta_back
        return StrokeTarget(k.turned(angle), angle, 1.0)
    if t < tl.t_contact_s:
        angle = -k.theta_back * (1.0 - ease_in(_frac(t, tl.t_cock_s, tl.t_contact_s), k.slope_in))
        return StrokeTarget(k.turned(angle), angle, 1.0)
    if t < tl.t_follow_end_s:
        angle = k.theta_follow * ease_out(_frac(t, tl.t_contact_s, tl.t_follow_end_s), k.slope_out)
        return StrokeTarget(k.turned(angle), angle, 1.0)
    s = minimum_jerk(_frac(t, tl.t_follow_end_s, tl.t_recover_end_s))
    return StrokeTarget(interpolate_pose(k.follow, k.ready, s), k.theta_follow, 1.0 - s)


def right_wrist_target(
    status: SwingStatus, T_world_pelvis: np.ndarray, config: TargetConfig
) -> np.ndarray:
    """Right VR wrist target (4, 4) in the pelvis frame for the swing status (ready pose when idle)."""
    return stroke_target(status, T_world_pelvis, config).T_pelvis_right_wrist


def head_target(
    p_pelvis_look: np.ndarray | None, config: TargetConfig, stroke_yaw_rad: float | None = None, blend: float = 0.0,
    keep_pitch: bool = False,
) -> np.ndarray:
    """Head (torso + 0.35 m) target (4, 4): forward axis towards a pelvis-frame point, within the limits;
    during a stroke its yaw is blended (weight ``blend``) onto the stroke's torso yaw, level (``keep_pitch``:
    the pitch stays on the point)."""
    p_torso = np.asarray(config.p_pelvis_torso_m)
    head_offset = np.asarray(config.p_pelvis_head_m) - p_torso
    yaw = pitch = 0.0
    if p_pelvis_look is not None:
        d = np.asarray(p_pelvis_look, dtype=float) - np.asarray(config.p_pelvis_head_m)
        yaw = float(np.clip(math.atan2(d[1], d[0]), -config.head_yaw_limit_rad, config.head_yaw_limit_rad))
        pitch = float(np.clip(math.atan2(-d[2], math.hypot(d[0], d[1])), -config.head_pitch_limit_rad, config.head_pitch_limit_rad))
    if stroke_yaw_rad is not None:
        w = min(max(float(blend), 0.0), 1.0)
        yaw, pitch = (1.0 - w) * yaw + w * float(stroke_yaw_rad), pitch if keep_pitch else (1.0 - w) * pitch
    c, s = math.cos(pitch), math.sin(pitch)
    R = rot_z(yaw) @ np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return make_transform(R, p_torso + R @ head_offset)


def mode_for_speed(speed_mps: float) -> LocomotionMode:
    """SONIC locomotion band for a commanded planar speed [m/s] (IDLE only at zero, so that
    turning in place gets a walking mode)."""
    return command_mode_for_speed(speed_mps, idle_below_mps=0.0)


def nav_command(
    T_world_pelvis: np.ndarray,
    p_world_goal_xy: np.ndarray | None,
    psi_goal_rad: float | None,
    config: TargetConfig,
    previous: NavCommand | None = None,
    dt_s: float | None = None,
    v_world_base_xy: np.ndarray | None = None,
) -> NavCommand:
    """u_nav towards a planar goal: speed <= max and <= sqrt(2 a d) (can still brake to a stop at the goal),
    and within a_max * dt of the previous command when given; mode from the commanded speed.

    With the base's measured planar velocity v_world_base_xy (2,) [m/s] and config.brake_for_latency, d is
    the distance left after the command latency at the base's speed towards the goal: a command takes effect
    that much later, so braking on the distance now runs v * latency past the goal."""
    yaw_now = yaw_of_matrix(T_world_pelvis[:3, :3])
    psi = yaw_now if psi_goal_rad is None else float(psi_goal_rad)
    facing = np.array([math.cos(psi), math.sin(psi), 0.0])
    movement = np.zeros(3)
    speed = 0.0
    if p_world_goal_xy is not None:
        delta = np.asarray(p_world_goal_xy, dtype=float)[:2] - T_world_pelvis[:2, 3]
        distance = float(np.hypot(delta[0], delta[1]))
        if distance > config.arrive_tolerance_m:
            movement = np.array([delta[0] / distance, delta[1] / distance, 0.0])
            lim = config.limits
            d_brake = distance - config.arrive_tolerance_m
            if config.brake_for_latency and v_world_base_xy is not None:
                v_towards = float(np.asarray(v_world_base_xy, dtype=float)[:2] @ movement[:2])
                d_brake -= max(v_towards, 0.0) * lim.command_latency_s
            speed = min(lim.max_speed_mps, math.sqrt(2.0 * lim.max_accel_mps2 * max(d_brake, 0.0)))
    if previous is not None and dt_s is not None:
        speed = min(speed, previous.speed_mps + config.limits.max_accel_mps2 * max(dt_s, 0.0))
    mode = mode_for_speed(speed)
    if speed == 0.0 and abs(wrap_angle(psi - yaw_now)) > config.yaw_tolerance_rad:
        # Turning in place: a stepping mode with no movement, at the band's slowest speed.
        mode, speed, movement = LocomotionMode.SLOW_WALK, config.turn_speed_mps, np.zeros(3)
    return NavCommand(movement_world=movement, facing_world=facing, speed_mps=float(speed), mode=mode)


def t_before_contact(status: SwingStatus) -> bool:
    """True while the swing of ``status`` has not reached its contact time."""
    return status.timeline is not None and status.t_s < status.timeline.t_contact_s


def compute_task_command(
    plan: InterceptPlan | None,
    swing_status: SwingStatus,
    ball_estimate,
    T_world_pelvis: np.ndarray,
    config: TargetConfig = TargetConfig(),
    *,
    previous_nav: NavCommand | None = None,
    dt_s: float | None = None,
    v_world_base_xy: np.ndarray | None = None,
) -> TaskSpaceCommand:
    """u_plan for this command cycle. ball_estimate: a BallEstimate (x[:3] is the ball position) or None.
    v_world_base_xy: the base's measured planar velocity (2,) [m/s] (None: unknown; the stroke then predicts
    the base from the previous navigation command's velocity)."""
    T_world_pelvis = np.asarray(T_world_pelvis, dtype=float)
    T_pelvis_world = invert_transform(T_world_pelvis)
    phase = swing_status.phase
    committed = swing_status.committed_plan
    active = committed if committed is not None else (plan if plan is not None and plan.valid else None)
    # Head: the ball when estimated, else the planned contact, else straight ahead.
    look_world = None
    if ball_estimate is not None:
        look_world = np.asarray(ball_estimate.x, dtype=float)[:3]
    elif active is not None:
        look_world = active.p_world_hit
    look_pelvis = None if look_world is None else T_pelvis_world[:3, :3] @ look_world + T_pelvis_world[:3, 3]
    T_look = head_target(look_pelvis, config)
    look_yaw = math.atan2(T_look[1, 0], T_look[0, 0])
    v_base = None if previous_nav is None else previous_nav.speed_mps * np.asarray(previous_nav.movement_world, dtype=float)[:2]
    v_measured = None if v_world_base_xy is None else np.asarray(v_world_base_xy, dtype=float)[:2]
    if config.measured_base_velocity and v_measured is not None:
        v_base = v_measured
    stroke = stroke_target(swing_status, T_world_pelvis, config, approach_plan=active, look_yaw_rad=look_yaw, v_world_base_xy=v_base)
    # In APPROACH the unit turn (approach_turn_rad) turns the head's yaw with the torso, its pitch stays on the ball.
    T_head = head_target(look_pelvis, config, stroke.yaw_rad, stroke.blend, keep_pitch=phase == SwingPhase.APPROACH)
    T_left = make_transform(
        quat_wxyz_to_matrix(np.asarray(config.q_pelvis_left_support_wxyz)), np.asarray(config.p_pelvis_left_support_m)
    )
    if stroke.yaw_rad is not None:
        # The support arm turns with the torso.
        T_left = turn_about_axis(T_left, stroke.blend * stroke.yaw_rad, np.asarray(config.p_pelvis_swing_axis_m))
    T_right = stroke.T_pelvis_right_wrist
    height = active.base_height_m if active is not None else NOMINAL_PELVIS_HEIGHT_M
    stepping_in = phase in (SwingPhase.COCK, SwingPhase.CONTACT) and t_before_contact(swing_status)
    if active is not None and (phase == SwingPhase.APPROACH or stepping_in):
        # Approach, and keep closing on the base target through the backswing and forward swing (the
        # wrist keyframes are placed for the pelvis pose predicted at contact, so the arm takes up only
        # what the base will not have covered by then).
        nav = nav_command(T_world_pelvis, active.p_world_base_des, active.psi_des_rad, config, previous_nav, dt_s, v_measured)
    elif phase in (SwingPhase.READY, SwingPhase.APPROACH) and active is None and plan is not None and plan.pursuit_base_xy is not None:
        # No feasible contact (yet, or any more), but a predicted one out of reach: close in on its base
        # target. In APPROACH this keeps the base running when a plan turns infeasible mid-approach (the
        # prediction moved the contact beyond what the base covers in time), instead of stopping it dead.
        nav = nav_command(T_world_pelvis, plan.pursuit_base_xy, plan.pursuit_yaw_rad, config, previous_nav, dt_s, v_measured)
    elif phase == SwingPhase.READY and active is None and config.p_world_ready_xy is not None and ball_estimate is None:
        # Walk to the ready position only while no ball is tracked: heading there with a ball incoming (its
        # plan not yet valid) carries the base away from a ball on the other side just when it must go there.
        nav = nav_command(T_world_pelvis, np.asarray(config.p_world_ready_xy), config.ready_yaw_rad, config, previous_nav, dt_s, v_measured)
    else:
        # After contact, recovering, ready or stopped: hold the base and its current heading.
        nav = nav_command(T_world_pelvis, None, None, config, previous_nav, dt_s, v_measured)
    return TaskSpaceCommand(
        T_pelvis_head=T_head, T_pelvis_left_wrist=T_left, T_pelvis_right_wrist=T_right,
        base_height_m=float(height), nav=nav, compliance=config.compliance, t_s=float(swing_status.t_s),
    )  # fmt: skip
