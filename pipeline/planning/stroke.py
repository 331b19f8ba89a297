"""The stroke (paper V-C): right-wrist keyframes for a plan, the pelvis pose at contact, and the wrist target per phase.

SONIC's right VR point follows keyframes in the pelvis frame:

    ready --(APPROACH: contact pose turned by the torso's ball-looking yaw)
          --(COCK, minimum-jerk torso turn)--> cock
          --(rotation about the waist-yaw axis, cubic ease-in)--> contact at t_hit
          --(rotation about the waist-yaw axis, cubic ease-out)--> follow at the end of FOLLOW_THROUGH
          --(RECOVER, minimum-jerk SE(3) geodesic)--> ready

The contact keyframe puts the racket's string-bed centre on p_hit with the face normal on
the impact model's n and the shaft along the contact template's shaft direction. Cock and
follow are the contact pose turned rigidly about the vertical waist-yaw axis by -theta_b and
+theta_f: the stroke is a torso rotation that carries a fixed arm, so the weak wrist
(5 N m) and the 25 N m shoulder only hold the posture while the 88 N m waist yaw drives the
racket. With r the horizontal distance of the string-bed centre from the axis, the racket
speed V at contact needs a waist rate V / r; a constant-acceleration stroke over the forward
swing time T turns theta_b = V T / (2 r) (clipped to a range; the cubic end slope
k = V T / (r theta_b) <= 3 keeps it monotone), and the racket then moves horizontally along
z x (p_centre - p_axis), the swing direction the planner solves the impact for.

The keyframes are placed relative to the pelvis *at contact* (pelvis_at_contact: where the base
gets to by t_hit under navigation's law), so that the racket rides with a base still closing in
and the arm holds its stroke posture; the stroke is shaped for the planned racket speed less the
base's speed along the swing, which the racket gets by riding with it.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from pipeline.frames import interpolate_pose, invert_transform, make_transform, quat_wxyz_to_matrix, rot_z, wrap_angle
from pipeline.planning.base_motion import BaseMotionLimits, BasePose, predict_pursuit, reachable_pose
from pipeline.planning.easing import ease_in, ease_out, minimum_jerk, phase_fraction
from pipeline.planning.plan import InterceptPlan, SwingPhase
from pipeline.planning.swing import SwingConfig, SwingStatus
from pipeline.planning.targets_config import TargetConfig
from pipeline.robot import SONIC_RIGHT_WRIST_OFFSET_M


def swing_tangent_pelvis(p_pelvis_centre: np.ndarray, p_pelvis_axis: np.ndarray) -> np.ndarray:
    """Unit horizontal direction (3,) of a racket point turning positively about the vertical axis through p_axis."""
    r = np.asarray(p_pelvis_centre, dtype=float)[:2] - np.asarray(p_pelvis_axis, dtype=float)[:2]
    t = np.array([-r[1], r[0], 0.0])
    return t / max(float(np.linalg.norm(t)), 1e-9)


def turn_about_axis(T: np.ndarray, angle_rad: float, p_axis: np.ndarray) -> np.ndarray:
    """T (4, 4) turned by angle_rad about the vertical axis through p_axis (3,)."""
    R = rot_z(angle_rad)
    A = make_transform(R, np.asarray(p_axis, dtype=float) - R @ np.asarray(p_axis, dtype=float))
    return A @ T


def ready_pose(config: TargetConfig) -> np.ndarray:
    """Right VR wrist ready pose (4, 4) in the pelvis frame."""
    return make_transform(quat_wxyz_to_matrix(np.asarray(config.q_pelvis_ready_wxyz)), np.asarray(config.p_pelvis_ready_m))


class SwingKeyframes:
    """The right-wrist keyframe poses (4, 4), pelvis frame, for one plan and pelvis pose, and the stroke angles."""

    def __init__(
        self, plan: InterceptPlan, T_pelvis_world: np.ndarray, config: TargetConfig, swing: SwingConfig,
        base_speed_along_mps: float = 0.0,
    ) -> None:  # fmt: skip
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
        t_in, t_out = swing.forward_swing_s, swing.forward_swing_s + swing.follow_through_s
        rate = speed / self.radius_m  # waist rate at contact [rad/s]
        self.theta_back = float(np.clip(0.5 * rate * t_in, *config.backswing_range_rad))
        self.theta_follow = float(np.clip(0.5 * rate * t_out, *config.follow_range_rad))
        self.unit_turn = min(config.approach_turn_rad, self.theta_back)  # backswing taken early, in APPROACH
        # Normalised end slopes of the strokes that give speed V at contact (<= 3 keeps them monotone).
        self.slope_in = min(rate * t_in / self.theta_back, 3.0)
        self.slope_out = min(rate * t_out / self.theta_follow, 3.0)
        self.cock = self.turned(-self.theta_back)
        self.follow = self.turned(self.theta_follow)
        self.ready = ready_pose(config)

    def turned(self, angle_rad: float, T: np.ndarray | None = None) -> np.ndarray:
        """A pose (default: the contact pose) turned rigidly by angle_rad about the vertical stroke axis."""
        return turn_about_axis(self.contact if T is None else T, angle_rad, self.p_axis)


def pelvis_at_contact(
    plan: InterceptPlan, T_world_pelvis: np.ndarray, t_s: float, config: TargetConfig, limits: BaseMotionLimits,
    v_world_xy: np.ndarray | None = None,
) -> np.ndarray:  # fmt: skip
    """Predicted pelvis pose (4, 4) at the plan's contact, from the base's planar velocity v_world_xy (2,) [m/s]
    (None: from rest), at the current height and tilt; the current pose once t_hit has passed or the plan has
    no base target.

    The position is base_motion.predict_pursuit's (navigation's law through the latency and the acceleration
    limit: a base too fast to stop at its target overshoots it, and a stroke placed for the target would then
    ask the arm for the overshoot); the heading is base_motion.reachable_pose's."""
    T = np.asarray(T_world_pelvis, dtype=float)
    lead = float(plan.t_hit_s) - float(t_s)
    target = np.asarray(plan.p_world_base_des, dtype=float)[:2]
    if not (lead > 0.0 and np.all(np.isfinite(target)) and math.isfinite(plan.psi_des_rad)):
        return T
    pose = BasePose.from_transform(T)
    at = reachable_pose(pose, target, float(plan.psi_des_rad), lead, limits, v_world_xy)
    p_xy, _ = predict_pursuit(pose.p_world_xy, v_world_xy, target, lead, limits, config.arrive_tolerance_m,
                              yaw_rad=float(plan.psi_des_rad))
    R = rot_z(wrap_angle(at.yaw_rad - pose.yaw_rad)) @ T[:3, :3]
    return make_transform(R, np.array([p_xy[0], p_xy[1], T[2, 3]]))


class StrokeTarget(NamedTuple):
    """Right VR wrist target (4, 4) and the stroke's torso yaw (None outside the swing) with its blend weight."""

    T_pelvis_right_wrist: np.ndarray
    yaw_rad: float | None
    blend: float


def keyframes_at_contact(
    plan: InterceptPlan, T_world_pelvis: np.ndarray, t_s: float, config: TargetConfig, swing: SwingConfig,
    limits: BaseMotionLimits, v_world_base_xy: np.ndarray | None,
) -> SwingKeyframes:  # fmt: skip
    """The plan's keyframes placed for the pelvis pose predicted at contact (from the base velocity (2,) [m/s])."""
    T = pelvis_at_contact(plan, T_world_pelvis, t_s, config, limits, v_world_base_xy)
    along = 0.0
    if v_world_base_xy is not None and np.all(np.isfinite(plan.d_swing_world)):
        along = float(np.asarray(v_world_base_xy, dtype=float)[:2] @ np.asarray(plan.d_swing_world, dtype=float)[:2])
    return SwingKeyframes(plan, invert_transform(T), config, swing, base_speed_along_mps=along)


def stroke_target(
    status: SwingStatus, T_world_pelvis: np.ndarray, config: TargetConfig, swing: SwingConfig, limits: BaseMotionLimits,
    *, approach_plan: InterceptPlan | None = None, look_yaw_rad: float = 0.0, v_world_base_xy: np.ndarray | None = None,
) -> StrokeTarget:  # fmt: skip
    """Right VR wrist target and torso (head) yaw of the stroke for the swing status (ready pose when idle).

    In APPROACH with a plan the arm takes its contact posture early (the contact pose turned by the torso's
    ball-looking yaw ``look_yaw_rad``), so that the backswing only turns the torso. The keyframes are placed
    for the pelvis pose predicted at contact (pelvis_at_contact, from the base velocity ``v_world_base_xy``)."""
    plan, tl, t = status.committed_plan, status.timeline, status.t_s
    if status.phase == SwingPhase.APPROACH and approach_plan is not None and approach_plan.valid:
        k = keyframes_at_contact(approach_plan, T_world_pelvis, t, config, swing, limits, v_world_base_xy)
        if config.approach_turn_rad > 0.0:
            angle = look_yaw_rad - k.unit_turn
            return StrokeTarget(k.turned(angle), angle, 1.0)
        return StrokeTarget(k.turned(look_yaw_rad), None, 0.0)
    if plan is None or tl is None or not (status.phase.is_swinging or status.phase == SwingPhase.RECOVER):
        return StrokeTarget(ready_pose(config), None, 0.0)
    k = keyframes_at_contact(plan, T_world_pelvis, t, config, swing, limits, v_world_base_xy)
    t = t + config.tracking_lead_s
    if t < tl.t_cock_s:
        s = minimum_jerk(phase_fraction(t, tl.t_start_s, tl.t_cock_s))
        angle = (1.0 - s) * (look_yaw_rad - k.unit_turn) - s * k.theta_back
        return StrokeTarget(k.turned(angle), angle, 1.0)
    if t < tl.t_contact_s:
        angle = -k.theta_back * (1.0 - ease_in(phase_fraction(t, tl.t_cock_s, tl.t_contact_s), k.slope_in))
        return StrokeTarget(k.turned(angle), angle, 1.0)
    if t < tl.t_follow_end_s:
        angle = k.theta_follow * ease_out(phase_fraction(t, tl.t_contact_s, tl.t_follow_end_s), k.slope_out)
        return StrokeTarget(k.turned(angle), angle, 1.0)
    s = minimum_jerk(phase_fraction(t, tl.t_follow_end_s, tl.t_recover_end_s))
    return StrokeTarget(interpolate_pose(k.follow, k.ready, s), k.theta_follow, 1.0 - s)


def right_wrist_target(
    status: SwingStatus, T_world_pelvis: np.ndarray, config: TargetConfig, swing: SwingConfig, limits: BaseMotionLimits
) -> np.ndarray:
    """Right VR wrist target (4, 4) in the pelvis frame for the swing status (ready pose when idle)."""
    return stroke_target(status, T_world_pelvis, config, swing, limits).T_pelvis_right_wrist
