"""Tests for the task-space targets (pipeline.planning.targets and its stages stroke / head / navigation):
SE(3) wrist templates, head pointing, u_nav saturation, u_plan."""
import math

import numpy as np
import pytest

from pipeline.frames import invert_transform, make_transform, rot_z
from pipeline.planning.base_motion import BaseMotionLimits
from pipeline.planning.command import LocomotionMode, NavCommand
from pipeline.planning.head import head_target
from pipeline.planning.navigation import nav_command
from pipeline.planning.plan import InterceptPlan, NoPlan, Pursuit
from pipeline.planning.stroke import SwingKeyframes, pelvis_at_contact, right_wrist_target, turn_about_axis
from pipeline.planning.swing import SwingConfig, SwingPhase, SwingStatus, make_timeline
from pipeline.planning.targets import TargetConfig, compute_task_command
from pipeline.robot import SONIC_RIGHT_WRIST_OFFSET_M

CFG = TargetConfig(tracking_lead_s=0.0)  # keyframe geometry without the controller-delay preview
SWING = SwingConfig()
LIM = BaseMotionLimits()
T_HIT = 1.0


def _cmd(*args, **kwargs):
    return compute_task_command(*args, swing=SWING, limits=LIM, **kwargs)


def _pelvis(x=0.1, y=-0.3, yaw=0.1, z=0.79):
    return make_transform(rot_z(yaw), np.array([x, y, z]))


def _plan(speed=8.0):
    n = np.array([0.98, 0.05, 0.19])
    n /= np.linalg.norm(n)
    return InterceptPlan(
        t_plan_s=0.0, t_hit_s=T_HIT, p_world_hit=np.array([0.45, -1.0, 0.95]), v_world_hit=np.array([-8.0, 0, 1.0]),
        p_world_base_des=np.array([0.1, -0.3, 0.0]), psi_des_rad=0.1, base_height_m=0.78, d_swing_world=n,
        n_world_racket=n, R_world_racket=np.eye(3), racket_speed_mps=speed, v_world_out=np.array([15.0, 0, 3]),
        mode=SwingPhase.COCK, valid=True,
    )  # fmt: skip


def _status(t, phase, plan):
    tl = make_timeline(T_HIT - SWING.lead_time_s, T_HIT, SWING)
    return SwingStatus(t, phase, 0.0, tl.t_start_s, tl, plan)


def _phase_at(t, tl):
    if t < tl.t_cock_s:
        return SwingPhase.COCK
    if t < tl.t_contact_end_s:
        return SwingPhase.CONTACT
    if t < tl.t_follow_end_s:
        return SwingPhase.FOLLOW_THROUGH
    return SwingPhase.RECOVER


def test_interpolation_passes_exactly_through_templates_at_phase_boundaries():
    plan, T = _plan(), _pelvis()
    k = SwingKeyframes(plan, invert_transform(T), CFG, SWING)
    tl = make_timeline(T_HIT - SWING.lead_time_s, T_HIT, SWING)
    # Swing start: the contact posture turned by the torso's ball-looking yaw (0 here) less the unit turn,
    # taken in APPROACH.
    for t, expected in [(tl.t_start_s, k.turned(-k.unit_turn)), (tl.t_cock_s, k.cock), (tl.t_contact_s, k.contact),
                        (tl.t_follow_end_s, k.follow), (tl.t_recover_end_s, k.ready)]:  # fmt: skip
        got = right_wrist_target(_status(t, _phase_at(t, tl), plan), T, CFG, SWING, LIM)
        np.testing.assert_allclose(got, expected, atol=1e-9)


def test_contact_keyframe_puts_string_centre_on_ball_with_face_on_normal():
    plan, T = _plan(), _pelvis()
    k = SwingKeyframes(plan, invert_transform(T), CFG, SWING)
    T_world_vr = T @ k.contact
    R = T_world_vr[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    p_centre = T_world_vr[:3, 3] + R @ (np.array(CFG.racket_centre_in_wrist_m) - np.array(SONIC_RIGHT_WRIST_OFFSET_M))
    np.testing.assert_allclose(p_centre, plan.p_world_hit, atol=1e-12)
    np.testing.assert_allclose(R @ np.array(CFG.face_axis_wrist), plan.n_world_racket, atol=1e-12)


def test_wrist_moves_at_planned_racket_speed_through_contact():
    """The stroke turns the racket about the vertical waist axis: at contact the string-bed centre moves
    horizontally, perpendicular to its lever arm, at the planned racket speed, from both sides."""
    plan, T = _plan(speed=4.5), _pelvis()  # stroke angles inside their ranges with slopes <= 3
    k = SwingKeyframes(plan, invert_transform(T), CFG, SWING)
    h = 1e-4
    offset = np.array(CFG.racket_centre_in_wrist_m) - np.array(SONIC_RIGHT_WRIST_OFFSET_M)

    def p(t):
        tl = make_timeline(T_HIT - SWING.lead_time_s, T_HIT, SWING)
        T_vr = right_wrist_target(_status(t, _phase_at(t, tl), plan), T, CFG, SWING, LIM)
        return T_vr[:3, :3] @ offset + T_vr[:3, 3]  # string-bed centre, pelvis frame

    v_before = (p(T_HIT) - p(T_HIT - h)) / h
    v_after = (p(T_HIT + h) - p(T_HIT)) / h
    lever = p(T_HIT)[:2] - np.array(CFG.p_pelvis_swing_axis_m)[:2]
    tangent = np.array([-lever[1], lever[0], 0.0]) / np.linalg.norm(lever)
    for v in (v_before, v_after):
        # The stroke is shaped for the plan's speed times the controller-lag gain (1 reproduces the plan).
        np.testing.assert_allclose(v, CFG.stroke_speed_gain * plan.racket_speed_mps * tangent, rtol=0.02, atol=0.05)
    np.testing.assert_allclose(k.tangent, tangent, atol=1e-9)


def test_stroke_is_a_torso_turn_carrying_a_fixed_arm():
    """From cock to follow the wrist target is the contact pose turned by the head's yaw about the waist axis,
    so the arm joints relative to the torso do not move; the support arm turns with it."""
    plan, T = _plan(speed=6.0), _pelvis()
    k = SwingKeyframes(plan, invert_transform(T), CFG, SWING)
    tl = make_timeline(T_HIT - SWING.lead_time_s, T_HIT, SWING)
    axis = np.array(CFG.p_pelvis_swing_axis_m)
    for t in np.linspace(tl.t_cock_s, tl.t_follow_end_s - 1e-6, 9):
        status = _status(t, _phase_at(t, tl), plan)
        cmd = _cmd(plan, status, None, T, CFG)
        yaw = math.atan2(cmd.T_pelvis_head[1, 0], cmd.T_pelvis_head[0, 0])
        np.testing.assert_allclose(turn_about_axis(cmd.T_pelvis_right_wrist, -yaw, axis), k.contact, atol=1e-9)
    assert k.theta_back > 0.3 and k.theta_follow > k.theta_back  # a real backswing, a longer follow-through


def test_tracking_lead_previews_the_stroke_by_the_controller_delay():
    # What is sent at t is where the racket must be at t + lead: a pure time shift of the same stroke.
    plan, T = _plan(speed=5.0), _pelvis()
    lead = 0.06
    led = TargetConfig(tracking_lead_s=lead)
    tl = make_timeline(T_HIT - SWING.lead_time_s, T_HIT, SWING)
    for t in (T_HIT - 0.15, T_HIT - lead, T_HIT - 0.01, T_HIT + 0.05):
        got = right_wrist_target(_status(t, _phase_at(t, tl), plan), T, led, SWING, LIM)
        want = right_wrist_target(_status(t + lead, _phase_at(t + lead, tl), plan), T, CFG, SWING, LIM)
        np.testing.assert_allclose(got, want, atol=1e-12)


def test_ready_phase_walks_to_the_ready_position_and_holds_it_there():
    from pipeline.planning.swing import SwingStatus as S

    cfg = TargetConfig(p_world_ready_xy=(0.0, 0.6))
    idle = S(0.5, SwingPhase.READY, 0.0, math.nan, None, None)
    away = _cmd(None, idle, None, np.eye(4), cfg)
    assert away.nav.speed_mps > 0.0
    np.testing.assert_allclose(away.nav.movement_world[:2], [0.0, 1.0], atol=1e-12)  # straight to +y
    there = make_transform(np.eye(3), np.array([0.0, 0.6, 0.79]))
    assert _cmd(None, idle, None, there, cfg).nav.speed_mps == 0.0


def test_ready_phase_holds_the_base_while_a_ball_is_tracked_without_a_plan():
    from types import SimpleNamespace

    from pipeline.planning.swing import SwingStatus as S

    cfg = TargetConfig(p_world_ready_xy=(0.0, 0.6))
    idle = S(0.5, SwingPhase.READY, 0.0, math.nan, None, None)
    ball = SimpleNamespace(x=np.array([15.0, -1.0, 1.5, -18.0, 0.0, 1.0]))  # incoming, plan not valid yet
    cmd = _cmd(None, idle, ball, np.eye(4), cfg)
    assert cmd.nav.speed_mps == 0.0  # does not walk off to +y while the ball may come to -y


def test_ready_phase_pursues_an_out_of_reach_contact_instead_of_the_ready_position():
    from pipeline.planning.swing import SwingStatus as S

    cfg = TargetConfig(p_world_ready_xy=(0.0, 0.6))
    idle = S(0.5, SwingPhase.READY, 0.0, math.nan, None, None)
    plan = NoPlan.because(0.5, ("out of reach",), pursuit=Pursuit(np.array([0.0, -2.0]), 0.0))
    cmd = _cmd(plan, idle, None, np.eye(4), cfg)
    assert cmd.nav.speed_mps > 0.0
    np.testing.assert_allclose(cmd.nav.movement_world[:2], [0.0, -1.0], atol=1e-12)  # towards the contact, not +y


def test_approach_keeps_running_towards_a_contact_that_turned_infeasible():
    from pipeline.planning.swing import SwingStatus as S

    # Mid-approach the planner finds the contact no longer reachable in time (it judges from the pose); the
    # base must keep heading for the out-of-reach contact, not stop dead until APPROACH times out.
    approaching = S(0.8, SwingPhase.APPROACH, 0.0, math.nan, None, None)
    plan = NoPlan.because(0.8, ("out of reach",), pursuit=Pursuit(np.array([2.0, 1.0]), 0.0))
    cmd = _cmd(plan, approaching, None, np.eye(4), TargetConfig())
    assert cmd.nav.speed_mps > 1.0
    np.testing.assert_allclose(cmd.nav.movement_world[:2], np.array([2.0, 1.0]) / math.sqrt(5.0), atol=1e-12)
    # Without a pursuit target there is nothing to run to: the base holds.
    held = _cmd(NoPlan.because(0.8, ("no crossing",)), approaching, None, np.eye(4), TargetConfig())
    assert held.nav.speed_mps == 0.0


def test_head_forward_axis_points_at_ball_within_limits():
    ball = np.array([3.0, 1.0, 1.5])
    T = head_target(ball, CFG)
    direction = ball - T[:3, 3]
    cos = T[:3, 0] @ direction / np.linalg.norm(direction)
    assert math.acos(min(cos, 1.0)) < 0.03
    behind = head_target(np.array([-3.0, 0.5, 0.5]), CFG)
    assert math.atan2(behind[1, 0], behind[0, 0]) == pytest.approx(CFG.head_yaw_limit_rad)


def test_nav_saturates_speed_and_acceleration():
    T = _pelvis(0.0, 0.0, 0.0)
    far = nav_command(T, np.array([10.0, 0.0]), 0.0, CFG, LIM)
    assert far.speed_mps == pytest.approx(LIM.max_speed_mps) and far.mode == LocomotionMode.RUN
    np.testing.assert_allclose(far.movement_world, [1.0, 0.0, 0.0])
    near = nav_command(T, np.array([0.0, 0.3]), 0.0, CFG, LIM)  # must be able to stop: v <= sqrt(2 a d)
    d = 0.3 - CFG.arrive_tolerance_m
    assert near.speed_mps == pytest.approx(math.sqrt(2 * LIM.max_accel_mps2 * d))
    np.testing.assert_allclose(near.movement_world, [0.0, 1.0, 0.0])
    prev = NavCommand(movement_world=np.zeros(3), facing_world=np.array([1.0, 0, 0]), speed_mps=0.0, mode=LocomotionMode.IDLE)
    ramp = nav_command(T, np.array([10.0, 0.0]), 0.0, CFG, LIM, previous=prev, dt_s=0.02)
    assert ramp.speed_mps == pytest.approx(LIM.max_accel_mps2 * 0.02) and ramp.mode == LocomotionMode.SLOW_WALK
    there = nav_command(T, np.array([0.01, 0.0]), 0.0, CFG, LIM)
    assert there.speed_mps == 0.0 and there.mode == LocomotionMode.IDLE


def test_task_command_approach_walks_and_swing_holds():
    plan, T = _plan(), _pelvis(-1.0, 0.5, 0.0)
    approach = SwingStatus(0.2, SwingPhase.APPROACH, 0.0, math.nan, None, None)
    cmd = _cmd(plan, approach, None, T, CFG)
    goal = plan.p_world_base_des[:2] - T[:2, 3]
    np.testing.assert_allclose(cmd.nav.movement_world[:2], goal / np.linalg.norm(goal))
    assert cmd.nav.speed_mps > 0 and cmd.base_height_m == plan.base_height_m
    # Approaching, the arm already holds its contact posture (turned with the torso towards the ball: no
    # ball estimate here, so the head looks at the planned contact), placed for the pelvis at contact: the
    # base is 1.4 m away and cannot arrive in 0.8 s, so the wrist target lies between the contact posture
    # for the base target and the world-anchored contact (which would need the arm 1.4 m longer).
    yaw = math.atan2(cmd.T_pelvis_head[1, 0], cmd.T_pelvis_head[0, 0])
    T_target = make_transform(rot_z(plan.psi_des_rad), np.array([*plan.p_world_base_des[:2], T[2, 3]]))
    at_target = SwingKeyframes(plan, invert_transform(T_target), CFG, SWING).turned(yaw)
    world_anchored = SwingKeyframes(plan, invert_transform(T), CFG, SWING).turned(yaw)
    reach = lambda M: float(np.linalg.norm(M[:3, 3]))  # noqa: E731
    assert reach(at_target) < reach(cmd.T_pelvis_right_wrist) < reach(world_anchored) - 0.3
    # A base that arrives in time: the wrist target is the contact posture for the base target pose.
    near = make_transform(rot_z(0.0), np.array([0.0, -0.2, T[2, 3]]))
    cmd_near = _cmd(plan, approach, None, near, CFG)
    yaw_near = math.atan2(cmd_near.T_pelvis_head[1, 0], cmd_near.T_pelvis_head[0, 0])
    expected = SwingKeyframes(plan, invert_transform(T_target), CFG, SWING).turned(yaw_near)
    # (the pursuit stops inside nav's arrival tolerance of the base target)
    np.testing.assert_allclose(cmd_near.T_pelvis_right_wrist[:3, :3], expected[:3, :3], atol=1e-9)
    assert np.linalg.norm(cmd_near.T_pelvis_right_wrist[:3, 3] - expected[:3, 3]) <= CFG.arrive_tolerance_m + 1e-9
    swing = _cmd(plan, _status(T_HIT, SwingPhase.CONTACT, plan), None, T, CFG)
    assert swing.nav.speed_mps == 0.0 and swing.t_s == T_HIT
    # The contact target is fixed in the world: the same world pose whatever the pelvis pose.
    other = _pelvis(-0.9, 0.4, 0.2)
    swing2 = _cmd(plan, _status(T_HIT, SwingPhase.CONTACT, plan), None, other, CFG)
    np.testing.assert_allclose(T @ swing.T_pelvis_right_wrist, other @ swing2.T_pelvis_right_wrist, atol=1e-12)


def test_unit_turn_in_approach_turns_torso_and_racket_back_with_the_head_still_on_the_ball():
    import dataclasses

    from pipeline.planning.swing import SwingStatus as S

    turn = 0.4
    cfg = dataclasses.replace(CFG, approach_turn_rad=turn)
    plan, T = _plan(), _pelvis()
    ball = np.array([6.0, -0.8, 1.1])  # world, ahead of the robot
    approaching = S(0.3, SwingPhase.APPROACH, 0.0, math.nan, None, None)
    est = type("E", (), {"x": np.concatenate([ball, [-15.0, 0.0, 0.0]])})()
    plain = _cmd(plan, approaching, est, T, dataclasses.replace(CFG, approach_turn_rad=0.0))
    early = _cmd(plan, approaching, est, T, cfg)
    # The racket target is the no-turn approach pose turned back (clockwise seen from above) by the turn
    # about the stroke axis: same height, same distance from the axis.
    axis = np.asarray(cfg.p_pelvis_swing_axis_m)
    expected = turn_about_axis(plain.T_pelvis_right_wrist, -turn, axis)
    np.testing.assert_allclose(early.T_pelvis_right_wrist, expected, atol=1e-9)
    # The head (torso) yaw turns back by the same angle; its pitch still points at the ball.
    yaw = lambda M: math.atan2(M[1, 0], M[0, 0])  # noqa: E731
    assert yaw(early.T_pelvis_head) == pytest.approx(yaw(plain.T_pelvis_head) - turn, abs=1e-9)
    pitch = lambda M: math.asin(-M[2, 0])  # noqa: E731
    assert pitch(early.T_pelvis_head) == pytest.approx(pitch(plain.T_pelvis_head), abs=1e-9)
    assert abs(pitch(plain.T_pelvis_head)) > 0.01  # the check above is not vacuous


def test_backswing_starts_where_the_unit_turn_left_the_racket():
    import dataclasses

    cfg = dataclasses.replace(CFG, approach_turn_rad=0.4)
    plan, T = _plan(), _pelvis()
    est = type("E", (), {"x": np.array([6.0, -0.8, 1.1, -15.0, 0.0, 0.0])})()
    tl = make_timeline(T_HIT - SWING.lead_time_s, T_HIT, SWING)
    approach = _cmd(plan, SwingStatus(tl.t_start_s, SwingPhase.APPROACH, 0.0, math.nan, None, None), est, T, cfg)
    cock = _cmd(plan, SwingStatus(tl.t_start_s, SwingPhase.COCK, 0.0, tl.t_start_s, tl, plan), est, T, cfg)
    np.testing.assert_allclose(cock.T_pelvis_right_wrist, approach.T_pelvis_right_wrist, atol=1e-9)
    later = _cmd(plan, SwingStatus(tl.t_cock_s, SwingPhase.COCK, 0.0, tl.t_start_s, tl, plan), est, T, cfg)
    assert not np.allclose(later.T_pelvis_right_wrist, approach.T_pelvis_right_wrist, atol=1e-3)


def test_stroke_riding_with_a_moving_base_is_shaped_slower_by_the_base_speed_along_the_swing():
    plan, T = _plan(speed=8.0), _pelvis()
    still = SwingKeyframes(plan, invert_transform(T), CFG, SWING)
    moving = SwingKeyframes(plan, invert_transform(T), CFG, SWING, base_speed_along_mps=2.0)
    # Waist rate at contact = the ease-in end slope x backswing angle / forward-swing time; the base's 2 m/s
    # along the swing is subtracted from the racket speed the stroke itself must produce.
    def contact_speed(k):
        return k.slope_in * k.theta_back / SWING.forward_swing_s * k.radius_m
    assert contact_speed(still) == pytest.approx(CFG.stroke_speed_gain * 8.0, rel=1e-9)
    assert contact_speed(moving) == pytest.approx(CFG.stroke_speed_gain * 8.0 - 2.0, rel=1e-9)
    # However fast the base runs along the swing, the stroke keeps at least half its nominal speed.
    fast = SwingKeyframes(plan, invert_transform(T), CFG, SWING, base_speed_along_mps=20.0)
    assert contact_speed(fast) == pytest.approx(0.5 * CFG.stroke_speed_gain * 8.0, rel=1e-9)


def test_pelvis_at_contact_is_where_the_base_gets_to_by_the_contact():
    from pipeline.frames import yaw_of_matrix

    plan = _plan()  # base target (0.1, -0.3), heading 0.1 rad, contact at T_HIT = 1.0 s
    # Near, with time to spare: at the base target (within nav's arrival tolerance), at the current height.
    T = _pelvis(0.0, -0.2, 0.0, z=0.7)
    P = pelvis_at_contact(plan, T, 0.2, CFG, LIM)
    assert np.linalg.norm(P[:2, 3] - [0.1, -0.3]) <= CFG.arrive_tolerance_m + 1e-9 and P[2, 3] == 0.7
    assert yaw_of_matrix(P[:3, :3]) == pytest.approx(0.1)
    # Far (3.1 m, 0.8 s): from rest the base waits out the latency, accelerates at a_max to v_max and runs on
    # (it is never near enough to brake): x = a t1^2 / 2 + v_max (t - latency - t1), t1 = v_max / a_max.
    far = _pelvis(-3.0, -0.3, 0.1)
    P = pelvis_at_contact(plan, far, 0.2, CFG, LIM)
    t1 = LIM.max_speed_mps / LIM.max_accel_mps2
    d = 0.5 * LIM.max_accel_mps2 * t1**2 + LIM.max_speed_mps * (0.8 - LIM.command_latency_s - t1)
    np.testing.assert_allclose(P[:2, 3], [-3.0 + d, -0.3], atol=0.02)
    # Already running at 3 m/s towards the target, it gets further.
    P_run = pelvis_at_contact(plan, far, 0.2, CFG, LIM, np.array([3.0, 0.0]))
    assert P_run[0, 3] > P[0, 3] + 0.5
    # After the contact time: the current pose.
    np.testing.assert_allclose(pelvis_at_contact(plan, far, 1.1, CFG, LIM), far)


def test_pelvis_at_contact_follows_the_pursuit_through_an_overshoot():
    plan = _plan()  # base target (0.1, -0.3), contact at T_HIT = 1.0 s
    lim = LIM
    # Running at 2.5 m/s along +x, 0.1 m short of the target at t = 0.9 (0.1 s before contact): it cannot
    # stop there; at contact it has held its speed through the latency and braked at a_max for the rest.
    T = _pelvis(0.0, -0.3, 0.1)
    P = pelvis_at_contact(plan, T, 0.9, CFG, LIM, np.array([2.5, 0.0]))
    t_brake = 0.1 - lim.command_latency_s
    x = 2.5 * 0.1 - 0.5 * lim.max_accel_mps2 * t_brake**2
    assert P[0, 3] == pytest.approx(x, abs=0.01) and P[0, 3] > 0.1 + 0.05


def test_nav_brakes_a_latency_early_and_stops_at_the_goal():
    """Closed loop of nav_command and a base that realises each command one latency later under the
    acceleration limit (the executor's model): braking on the distance now overshoots by about v * latency;
    braking on the distance left after the latency stops at the goal."""
    lim = LIM
    dt = 0.01
    delay = int(round(lim.command_latency_s / dt))

    def run(measured_velocity: bool) -> float:
        cfg = TargetConfig(tracking_lead_s=0.0)
        x, v, furthest = 0.0, 2.5, 0.0
        queue = [v] * delay
        prev = None
        for _ in range(300):
            v_meas = np.array([v, 0.0]) if measured_velocity else None  # unknown velocity: no latency braking
            nav = nav_command(_pelvis(x, 0.0, 0.0), np.array([1.2, 0.0]), 0.0, cfg, LIM, prev, dt, v_meas)
            prev = nav
            queue.append(nav.speed_mps * nav.movement_world[0])
            v_cmd = queue.pop(0)
            dv = float(np.clip(v_cmd - v, -lim.max_accel_mps2 * dt, lim.max_accel_mps2 * dt))
            x += (v + 0.5 * dv) * dt
            v += dv
            furthest = max(furthest, x)
        return furthest - 1.2

    late, early = run(False), run(True)
    assert late > 0.5 * 2.5 * lim.command_latency_s  # about v * latency past the goal
    assert early < 0.02
