"""Tests for pipeline.planning.intercept: candidate selection, base placement, feasibility, hysteresis."""
import math
import os
from pathlib import Path

import numpy as np
import pytest

from pipeline.estimation.prediction import Crossing
from pipeline.frames import rot_z
from pipeline.kinematics.g1 import G1Kinematics
from pipeline.kinematics.reach import ReachConfig, build_reach_region
from pipeline.planning.base_motion import BasePose
from pipeline.planning.intercept import (
    InterceptPlanner,
    PlannerConfig,
    contact_template_from_kinematics,
    base_placement,
    desired_yaw,
)
from pipeline.planning.plan import NoPlan, SwingPhase
from pipeline.robot import CONTACT_ARM_POSTURE, CONTACT_TEMPLATE_M, RACKET_CENTRE_IN_WRIST_M, SONIC_RIGHT_WRIST_OFFSET_M
from sim.g1_model import resolve_g1_mjcf

Z0 = 0.95
HOME = BasePose(0.0, 0.0, 0.0)
# The reach region's contact point is SONIC's wrist point moved along the hand: put it on the racket centre.
RACKET_OFFSET_M = RACKET_CENTRE_IN_WRIST_M[0] - SONIC_RIGHT_WRIST_OFFSET_M[0]


@pytest.fixture(scope="module")
def kinematics():
    return G1Kinematics.from_mjcf(resolve_g1_mjcf().path)


@pytest.fixture(scope="module")
def reach(kinematics):
    return build_reach_region(kinematics, ReachConfig(racket_offset_m=RACKET_OFFSET_M, num_samples=20_000))


def _crossing(t, x, y, vx=-8.0, vy=0.0, vz=-1.0, after_bounce=True):
    return Crossing(t, np.array([x, y, Z0]), np.array([vx, vy, vz]), after_bounce, vz < 0, Z0)


def test_contact_template_is_the_racket_centre_at_the_contact_posture():
    mjcf = os.environ.get("CYBORACKET_G1_MJCF")
    if not mjcf or not Path(mjcf).is_file():
        pytest.skip("CYBORACKET_G1_MJCF not set: Unitree's G1 MJCF is needed for this comparison")
    kin = G1Kinematics.from_mjcf(mjcf)
    q = kin.q_from_named(CONTACT_ARM_POSTURE, kin.ready_q())
    np.testing.assert_allclose(contact_template_from_kinematics(kin, q), CONTACT_TEMPLATE_M, atol=5e-4)
    # Default racket of the simulation: the string-bed centre used as the contact point.
    from sim.racket import RacketConfig

    np.testing.assert_allclose(RacketConfig().p_wrist_strings_centre_m, RACKET_CENTRE_IN_WRIST_M)


def test_template_contact_is_inside_the_pinocchio_reach_region(reach):
    assert reach.contains(np.array(CONTACT_TEMPLATE_M))


def test_ball_to_the_right_places_the_template_on_the_contact(reach):
    cfg = PlannerConfig()
    planner = InterceptPlanner(reach, cfg)
    p_template_world = np.array(CONTACT_TEMPLATE_M[:2])
    # 0.8 m at the default limits takes well under a second: give it 1.4 s.
    c = _crossing(1.4, p_template_world[0], p_template_world[1] - 0.8, vx=-8.0, vy=0.5)
    plan = planner.update(0.0, [c], HOME, hit_height_m=Z0)
    assert plan.valid, plan.reasons
    r_hit = np.array(cfg.r_hit_m)
    p_base = np.array([plan.p_world_base_des[0], plan.p_world_base_des[1], plan.base_height_m])
    np.testing.assert_allclose(p_base + rot_z(plan.psi_des_rad) @ r_hit, c.p_world, atol=1e-12)
    # The base moves right (about 0.8 m) and faces within the band around the net.
    assert plan.p_world_base_des[1] < -0.5
    assert abs(plan.psi_des_rad) <= cfg.yaw_band_rad
    assert plan.required_base_speed_mps < cfg.limits.max_speed_mps
    np.testing.assert_allclose(np.linalg.norm(plan.d_swing_world), 1.0)
    assert plan.d_swing_world[0] > 0.8  # swinging towards the opponent


def _tangent_angle(cfg):
    r = np.array(cfg.r_hit_m) - np.array(cfg.swing_axis_m)
    return math.atan2(r[0], -r[1])  # heading of z x r: the stroke's swing direction at contact


def test_yaw_bisects_incoming_and_return_directions():
    """The swing (the waist stroke's tangent at the contact template) runs along the bisector of the
    reversed incoming direction and the return direction; the base turns right by the tangent's angle."""
    cfg = PlannerConfig()
    off = _tangent_angle(cfg)
    assert 0.3 < off < 0.6  # the template's contact sits right of and ahead of the waist axis
    # Ball arriving along -x, target straight ahead: swing towards the net.
    assert desired_yaw(np.array([0.0, 0.0, Z0]), np.array([-10.0, 0.0, 0.0]), cfg) == pytest.approx(-off)
    # Ball arriving diagonally from the left (moving to -y), target straight ahead: bisector half way.
    v = np.array([-10.0, -10.0 * math.tan(0.4), 0.0])
    target_dir = math.atan2(-0.0, 18.0)
    psi = desired_yaw(np.array([0.0, 0.0, Z0]), v, cfg)
    assert psi == pytest.approx(0.5 * (0.4 + target_dir) - off, abs=1e-9)
    # A wild angle is clipped to the band.
    assert desired_yaw(np.array([0.0, 0.0, Z0]), np.array([-1.0, 20.0, 0.0]), cfg) == pytest.approx(-cfg.yaw_band_rad)


def test_swing_direction_is_the_stroke_tangent_and_the_face_solves_the_return(reach):
    """The plan's racket moves horizontally along the stroke tangent; its face normal and speed give the
    planned outgoing ball velocity through the impact law."""
    from pipeline.planning.impact import ball_velocity_after_impact

    cfg = PlannerConfig()
    planner = InterceptPlanner(reach, cfg)
    c = _crossing(1.4, CONTACT_TEMPLATE_M[0], CONTACT_TEMPLATE_M[1] - 0.3, vx=-9.0, vz=-1.0)
    plan = planner.update(0.0, [c], HOME, hit_height_m=Z0)
    assert plan.valid, plan.reasons
    assert plan.d_swing_world[2] == pytest.approx(0.0)
    assert math.atan2(plan.d_swing_world[1], plan.d_swing_world[0]) == pytest.approx(plan.psi_des_rad + _tangent_angle(cfg))
    v_out = ball_velocity_after_impact(c.v_world, plan.n_world_racket, plan.racket_speed_mps * plan.d_swing_world, cfg.impact)
    np.testing.assert_allclose(v_out, plan.v_world_out, atol=1e-6)
    assert v_out[0] > 8.0 and v_out[2] > 0.0  # towards the opponent, rising


def test_far_ball_with_little_time_is_invalid_with_reason(reach):
    planner = InterceptPlanner(reach)
    plan = planner.update(0.0, [_crossing(0.3, 0.3, -6.0)], HOME, hit_height_m=Z0)
    assert not plan.valid
    assert any("outside the arm's reach" in r and "base needs" in r for r in plan.reasons), plan.reasons


def test_out_of_window_and_receding_balls_are_rejected(reach):
    planner = InterceptPlanner(reach)
    plan = planner.update(0.0, [_crossing(0.1, 0.3, -0.7), _crossing(1.0, 0.3, -0.7, vx=5.0)], HOME, hit_height_m=Z0)
    assert not plan.valid
    assert any("reaction window" in r for r in plan.reasons)
    assert any("moving away" in r for r in plan.reasons)


def test_pre_bounce_out_of_reach_is_skipped_for_post_bounce(reach):
    planner = InterceptPlanner(reach, PlannerConfig(prefer_after_bounce=False))
    pre = _crossing(0.35, 4.0, -0.7, vz=-4.0, after_bounce=False)  # descending over x = 4 m in 0.35 s
    post = _crossing(1.1, 0.3, -0.9, vz=1.5, after_bounce=True)  # rising after the bounce, near the robot
    plan = planner.update(0.0, [pre, post], HOME, hit_height_m=Z0)
    assert plan.valid and plan.crossing_index == 1 and plan.after_bounce
    assert any("crossing 0" in r for r in planner.update(0.0, [pre], HOME, hit_height_m=Z0).reasons)


def test_hysteresis_keeps_plan_under_jitter_and_follows_real_moves(reach):
    planner = InterceptPlanner(reach)
    rng = np.random.default_rng(3)
    first = planner.update(0.0, [_crossing(1.0, 0.3, -0.9)], HOME, hit_height_m=Z0)
    for k in range(1, 20):
        j = rng.uniform(-1, 1, 3)
        plan = planner.update(0.01 * k, [_crossing(1.0 + 0.005 * j[0], 0.3 + 0.015 * j[1], -0.9 + 0.015 * j[2])], HOME, hit_height_m=Z0)
        assert plan.valid and plan.t_hit_s == first.t_hit_s
        np.testing.assert_array_equal(plan.p_world_base_des, first.p_world_base_des)
    moved = planner.update(0.2, [_crossing(1.0, 0.3, -1.05)], HOME, hit_height_m=Z0)
    assert moved.p_world_hit[1] == pytest.approx(-1.05)


def test_no_thrashing_to_a_crossing_that_becomes_feasible(reach):
    planner = InterceptPlanner(reach, PlannerConfig(prefer_after_bounce=False))
    post = _crossing(1.1, 0.3, -0.9, vz=1.5, after_bounce=True)
    assert planner.update(0.0, [_crossing(0.35, 4.0, -0.7, after_bounce=False), post], HOME, hit_height_m=Z0).crossing_index == 1
    # The pre-bounce crossing is now right at the template: feasible, and earlier, but the plan stays.
    reachable_pre = _crossing(0.6, CONTACT_TEMPLATE_M[0], CONTACT_TEMPLATE_M[1], after_bounce=False)
    for k in range(5):
        plan = planner.update(0.01 * k, [reachable_pre, post], HOME, hit_height_m=Z0)
        assert plan.after_bounce and plan.crossing_index == 1


def test_fallback_bridges_a_short_dropout_then_expires(reach):
    cfg = PlannerConfig(fallback_max_age_s=0.3)
    planner = InterceptPlanner(reach, cfg)
    good = planner.update(0.0, [_crossing(1.0, 0.3, -0.9)], HOME, SwingPhase.APPROACH, hit_height_m=Z0)
    during = planner.update(0.1, [], HOME, SwingPhase.APPROACH, hit_height_m=Z0)
    assert during.valid and during.is_fallback and during.t_hit_s == good.t_hit_s
    assert any("no crossing" in r for r in during.reasons)
    assert not planner.update(0.5, [], HOME, hit_height_m=Z0).valid


def test_committed_crossing_is_kept_inside_t_min(reach):
    planner = InterceptPlanner(reach)
    planner.update(0.0, [_crossing(1.0, 0.3, -0.9)], HOME, hit_height_m=Z0)
    plan = planner.update(0.9, [_crossing(1.0, 0.3, -0.9)], HOME, SwingPhase.CONTACT, hit_height_m=Z0)
    assert plan.valid and not plan.is_fallback and plan.mode == SwingPhase.CONTACT
    fresh = InterceptPlanner(reach).update(0.9, [_crossing(1.0, 0.3, -0.9)], HOME, hit_height_m=Z0)
    assert not fresh.valid  # a new candidate 0.1 s out is below the reaction window


def _at(t, x, y, z, vx=-8.0, vz=1.0, after_bounce=True):
    return Crossing(t, np.array([x, y, z]), np.array([vx, 0.0, vz]), after_bounce, vz < 0, z)


def test_low_ball_is_planned_on_a_lower_hitting_height(reach):
    # A ball whose post-bounce apex stays below z0 only crosses lower planes: it must still be playable,
    # with the pelvis lowered so that the template reaches down to it.
    planner = InterceptPlanner(reach)
    plan = planner.update(0.0, [_at(0.8, 0.3, -0.7, 0.75, vz=0.5)], HOME, hit_height_m=Z0)
    assert plan.valid, plan.reasons
    assert plan.p_world_hit[2] == pytest.approx(0.75)
    assert plan.base_height_m == pytest.approx(max(0.75 - CONTACT_TEMPLATE_M[2], PlannerConfig().min_pelvis_height_m))
    assert plan.base_height_m < PlannerConfig().nominal_pelvis_height_m


def test_among_feasible_heights_the_one_leaving_more_base_time_wins_then_the_nominal(reach):
    cfg = PlannerConfig()
    # Both reachable without hurry: the nominal height is preferred.
    planner = InterceptPlanner(reach, cfg)
    easy = [_at(0.9, 0.3, -0.7, 1.15), _at(0.95, 0.3, -0.7, 0.95)]
    assert planner.update(0.0, easy, HOME, hit_height_m=Z0).p_world_hit[2] == pytest.approx(0.95)
    # The nominal-height contact is 1 m away with 0.6 s left; a later, higher one at the same place leaves
    # the base more time: that one is taken.
    planner = InterceptPlanner(reach, cfg)
    tight = [_at(0.6, 0.3, -1.7, 0.95), _at(1.0, 0.3, -1.7, 1.05)]
    plan = planner.update(0.0, tight, HOME, hit_height_m=Z0)
    assert plan.valid and plan.p_world_hit[2] == pytest.approx(1.05)


def test_the_hit_plane_z0_is_the_preferred_height(reach):
    """The height preference is the hit plane z0 handed in (the console's "hit height z0" slider), not a
    second planner field: with both contacts easy, moving z0 to 1.15 m takes the 1.15 m contact."""
    easy = [_at(0.9, 0.3, -0.7, 1.15), _at(0.95, 0.3, -0.7, 0.95)]
    for z0 in (0.95, 1.15):
        plan = InterceptPlanner(reach, PlannerConfig()).update(0.0, easy, HOME, hit_height_m=z0)
        assert plan.valid and plan.p_world_hit[2] == pytest.approx(z0)


def test_out_of_reach_ball_gives_a_pursuit_target_that_puts_the_template_on_it(reach):
    """No feasible contact: the invalid plan still names the base pose that would put the contact template on
    the ball, so the base can close in while the contact is out of reach."""
    planner = InterceptPlanner(reach)
    p_hit = np.array([0.3, -6.0, Z0])
    plan = planner.update(0.0, [_crossing(0.3, p_hit[0], p_hit[1])], HOME, hit_height_m=Z0)
    assert isinstance(plan, NoPlan) and not plan.valid and plan.pursuit is not None
    p_base_xy, yaw = plan.pursuit
    r_hit = rot_z(yaw) @ np.array(CONTACT_TEMPLATE_M)
    np.testing.assert_allclose(p_base_xy + r_hit[:2], p_hit[:2], atol=1e-9)
    # It lies towards the ball: moving there shortens the distance from the contact template to the ball.
    home_contact = (rot_z(HOME.yaw_rad) @ np.array(CONTACT_TEMPLATE_M))[:2]
    assert np.linalg.norm(p_base_xy) < np.linalg.norm(p_hit[:2] - home_contact) + 1e-9
    assert p_base_xy[1] < -4.0
    # Nothing predicted: no pursuit.
    assert planner.update(0.1, [], HOME, hit_height_m=Z0).pursuit is None


def test_a_base_already_walking_towards_the_contact_gets_a_plan_that_from_rest_would_not(reach):
    # Contact 0.8 s ahead whose base target lies 1.3 m in front: from rest the base covers a t^2 / 4 =
    # 0.68 m of it in the 0.74 s after the latency; walking at 2.5 m/s it coasts 0.15 m through the latency
    # and then covers 1.3 m (accelerate to 3 m/s, brake to rest), so the contact comes within reach.
    cfg = PlannerConfig()
    p_hit = np.array([3.0, -0.4, Z0])
    v_hit = np.array([-8.0, 0.0, -1.0])
    p_base, _ = base_placement(p_hit, desired_yaw(p_hit, v_hit, cfg), cfg)
    start = BasePose(float(p_base[0]) - 1.3, float(p_base[1]), 0.0)
    dt, v = 0.01, 2.5
    before = BasePose(start.x_m - v * dt, start.y_m, 0.0)
    crossing = Crossing(0.8, p_hit, v_hit, True, True, Z0)
    del before, dt  # the velocity is measured by the core (PipelineCore.base_velocity) and handed in
    at_rest = InterceptPlanner(reach).update(0.0, [crossing], start, hit_height_m=Z0)
    assert not at_rest.valid, at_rest.reasons
    walking = InterceptPlanner(reach, cfg)
    plan = walking.update(0.0, [crossing], start, hit_height_m=Z0, v_world_base_xy=np.array([v, 0.0]))
    assert plan.valid, plan.reasons
    # The same planner told the base is at rest refuses it.
    assert not InterceptPlanner(reach, cfg).update(0.0, [crossing], start, v_world_base_xy=np.zeros(2), hit_height_m=Z0).valid


def test_provisional_pursuit_steps_sideways_to_put_the_contact_template_on_the_balls_line():
    from pipeline.planning.intercept import provisional_pursuit

    cfg = PlannerConfig()
    pose = BasePose(0.4, 0.2, 0.0)
    # Far, uncertain track: the ball will cross the nominal height 2 m to the robot's right (y = -1.8 m).
    far = [_at(1.0, 3.0, -1.8, 0.65, vz=-1.0), _at(0.9, 3.5, -1.8, Z0, vz=-1.0), _at(0.7, 6.0, -1.8, Z0, vz=2.0, after_bounce=False)]
    p_xy, psi = provisional_pursuit(far, pose, cfg, Z0)
    assert p_xy[0] == pytest.approx(0.4)  # x (range, the noisy direction) is left alone
    # With the base there and heading psi, the contact template's lateral offset lands on y = -1.8 m.
    r = rot_z(psi) @ np.asarray(cfg.r_hit_m)
    assert p_xy[1] + r[1] == pytest.approx(-1.8)
    assert provisional_pursuit([_at(0.5, 3.0, -1.8, Z0, vx=4.0)], pose, cfg, Z0) is None  # going away: nothing
