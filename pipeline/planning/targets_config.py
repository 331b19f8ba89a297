"""TargetConfig: the parameters of task-space target generation (stroke, head, navigation); numpy-free."""
from __future__ import annotations

from dataclasses import dataclass

from pipeline.robot import RACKET_CENTRE_IN_WRIST_M


@dataclass(frozen=True, kw_only=True)
class TargetConfig:
    """Task-space target generation parameters (poses are SONIC VR points in the pelvis frame).

    The swing timing (PipelineConfig.swing) and the base motion limits (PipelineConfig.planner.limits)
    are not repeated here: compute_task_command takes them as arguments.

    p_pelvis_ready_m / q_pelvis_ready_wxyz: right wrist ready pose [m, -] (READY_ARM_POSTURE FK)
    p_pelvis_left_support_m / q_pelvis_left_support_wxyz: left wrist support pose [m, -]
    p_pelvis_head_m: head point, torso_link + SONIC_HEAD_OFFSET_M at zero waist [m]
    p_pelvis_torso_m: torso_link origin, the head target's pivot [m]
    head_yaw_limit_rad / head_pitch_limit_rad: head (torso) orientation limits, each in (0, pi/2) [rad]
    racket_centre_in_wrist_m: string-bed centre in right_wrist_yaw_link [m]
    face_axis_wrist / shaft_axis_wrist: racket face normal and shaft in the wrist frame, unit (3,) [-]
    shaft_heading_frame: preferred shaft direction at contact in the base heading frame, unit (3,) [-]
        (from CONTACT_ARM_POSTURE: pointing to the robot's right)
    backswing_range_rad / follow_range_rad: (min, max) stroke angles before / after contact about the
        waist-yaw axis, 0 < min <= max [rad]
    p_pelvis_swing_axis_m: a point of the vertical stroke axis (the waist-yaw joint) [m]
    arrive_tolerance_m / yaw_tolerance_rad: nav stops inside these, >= 0 [m, rad]
    turn_speed_mps: speed sent with SLOW_WALK while only turning in place, in [0.1, 0.8] [m/s]
    compliance: VR compliance for left arm, right arm, head, each in [0, 1] [-]
    approach_turn_rad: the early part of the backswing taken in APPROACH (a player's unit turn), in
        [0, backswing_range_rad[1]]: the torso and the racket turn back by this much (at most the full
        backswing) while the base runs and the head keeps its pitch on the ball, so that a late commit has
        less backswing left; well inside the camera's half field of view, so the ball stays in sight [rad]
    tracking_lead_s: the right-wrist swing is previewed by this much, >= 0: the target sent at t is the
        keyframe pose for t + tracking_lead_s, so that the whole-body controller's command-to-motion
        delay (message latency, IK/policy period, servo lag) puts the racket there at that time [s]
    stroke_speed_gain: the stroke is shaped for this multiple of the plan's racket speed, >= 1 [-]: the
        whole-body controller realises a fast stroke short of its keyframes (lag under torque limits); the
        gain is the inverse of the fraction of the commanded contact speed it reaches
    p_world_ready_xy / ready_yaw_rad: where the base waits for a ball in READY (a player's ready
        position; None: stay where it is) [m, rad]. With a forehand-only swing the racket contact sits
        to the robot's right, so the position that centres the reachable band on the court is left of
        the centre mark. The base goes there only while no ball is tracked.

    The stroke keyframes are always placed for the pelvis pose predicted at contact (stroke.pelvis_at_contact)
    and navigation always brakes a command latency early (navigation.nav_command); docs/BENCHMARKS.md has the
    trials behind those choices and behind the defaults here.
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
    compliance: tuple[float, float, float] = (0.5, 0.5, 0.0)
    approach_turn_rad: float = 0.4
    tracking_lead_s: float = 0.06
    stroke_speed_gain: float = 1.2
    p_world_ready_xy: tuple[float, float] | None = (0.0, 0.6)
    ready_yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        for name in ("backswing_range_rad", "follow_range_rad"):
            lo, hi = getattr(self, name)
            if not 0.0 < lo <= hi:
                raise ValueError(f"TargetConfig.{name} must satisfy 0 < min <= max, got {getattr(self, name)!r}")
        if self.tracking_lead_s < 0.0 or self.approach_turn_rad < 0.0 or self.arrive_tolerance_m < 0.0:
            raise ValueError("TargetConfig.tracking_lead_s, approach_turn_rad and arrive_tolerance_m must be >= 0")
        if not self.stroke_speed_gain > 0.0:
            raise ValueError(f"TargetConfig.stroke_speed_gain must be > 0, got {self.stroke_speed_gain!r}")
