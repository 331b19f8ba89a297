"""Task-space targets (paper V-C): the plan and swing phase become u_plan = (T_head, T_wrist^L, T_wrist^R, h_base, u_nav).

This module is the assembly; the parts are separate stages:

* stroke.py: the right (racket) wrist's keyframes for a plan, the pelvis pose at contact, and the
  wrist target per swing phase (easing.py holds the time scalings, frames.interpolate_pose the
  SE(3) geodesic of the recovery);
* head.py: the head (torso) target, towards the ball within yaw / pitch limits, turned with the stroke;
* navigation.py: u_nav towards the base target, saturated so the base can still stop there.

The head (torso) target turns with the stroke (its yaw is the stroke angle, blended in over the
backswing and out over the recovery) and so does the left-wrist support pose, so the whole-body
controller realises the stroke with the waist. Ready and the left-wrist support pose are the VR
points of the kinematics' READY_ARM_POSTURE.
"""
from __future__ import annotations

import math

import numpy as np

from pipeline.frames import invert_transform, make_transform, quat_wxyz_to_matrix
from pipeline.planning.base_motion import BaseMotionLimits
from pipeline.planning.command import NavCommand, TaskSpaceCommand
from pipeline.planning.head import head_target
from pipeline.planning.navigation import nav_command
from pipeline.planning.plan import InterceptPlan, NoPlan, Plan, SwingPhase
from pipeline.planning.stroke import stroke_target, turn_about_axis
from pipeline.planning.swing import SwingConfig, SwingStatus
from pipeline.planning.targets_config import TargetConfig
from pipeline.robot import NOMINAL_PELVIS_HEIGHT_M

__all__ = ["TargetConfig", "compute_task_command", "t_before_contact"]


def t_before_contact(status: SwingStatus) -> bool:
    """True while the swing of ``status`` has not reached its contact time."""
    return status.timeline is not None and status.t_s < status.timeline.t_contact_s


def compute_task_command(
    plan: Plan | None,
    swing_status: SwingStatus,
    ball_estimate,
    T_world_pelvis: np.ndarray,
    config: TargetConfig,
    *,
    swing: SwingConfig,
    limits: BaseMotionLimits,
    previous_nav: NavCommand | None = None,
    dt_s: float | None = None,
    v_world_base_xy: np.ndarray | None = None,
) -> TaskSpaceCommand:
    """u_plan for this command cycle.

    plan: this cycle's InterceptPlan or NoPlan (None: none yet); ball_estimate: a BallEstimate (x[:3] is the
    ball position) or None; swing: the swing timing (PipelineConfig.swing); limits: the base motion limits
    (PipelineConfig.planner.limits); v_world_base_xy: the base's measured planar velocity (2,) [m/s] (None:
    unknown; the stroke then predicts the base from the previous navigation command's velocity)."""
    T_world_pelvis = np.asarray(T_world_pelvis, dtype=float)
    T_pelvis_world = invert_transform(T_world_pelvis)
    phase = swing_status.phase
    committed = swing_status.committed_plan
    active: InterceptPlan | None = committed if committed is not None else (plan if isinstance(plan, InterceptPlan) else None)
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
    if v_measured is not None:
        v_base = v_measured
    stroke = stroke_target(
        swing_status, T_world_pelvis, config, swing, limits, approach_plan=active, look_yaw_rad=look_yaw, v_world_base_xy=v_base
    )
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
        nav = nav_command(T_world_pelvis, active.p_world_base_des, active.psi_des_rad, config, limits, previous_nav, dt_s, v_measured)
    elif phase in (SwingPhase.READY, SwingPhase.APPROACH) and active is None and isinstance(plan, NoPlan) and plan.pursuit is not None:
        # No feasible contact (yet, or any more), but a predicted one out of reach: close in on its base
        # target. In APPROACH this keeps the base running when a plan turns infeasible mid-approach (the
        # prediction moved the contact beyond what the base covers in time), instead of stopping it dead.
        nav = nav_command(T_world_pelvis, plan.pursuit.p_world_base_xy, plan.pursuit.yaw_rad, config, limits, previous_nav, dt_s, v_measured)
    elif phase == SwingPhase.READY and active is None and config.p_world_ready_xy is not None and ball_estimate is None:
        # Walk to the ready position only while no ball is tracked: heading there with a ball incoming (its
        # plan not yet valid) carries the base away from a ball on the other side just when it must go there.
        nav = nav_command(T_world_pelvis, np.asarray(config.p_world_ready_xy), config.ready_yaw_rad, config, limits, previous_nav, dt_s, v_measured)
    else:
        # After contact, recovering, ready or stopped: hold the base and its current heading.
        nav = nav_command(T_world_pelvis, None, None, config, limits, previous_nav, dt_s, v_measured)
    return TaskSpaceCommand(
        T_pelvis_head=T_head, T_pelvis_left_wrist=T_left, T_pelvis_right_wrist=T_right,
        base_height_m=float(height), nav=nav, compliance=config.compliance, t_s=float(swing_status.t_s),
    )  # fmt: skip
