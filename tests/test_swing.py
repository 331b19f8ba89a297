"""Tests for pipeline.planning.swing: the swing state machine on scripted timelines."""
import math

import numpy as np

from pipeline.planning.base_motion import BasePose
from pipeline.planning.intercept import InterceptPlan
from pipeline.planning.swing import SwingConfig, SwingPhase, SwingStateMachine

DT = 0.01
CFG = SwingConfig()
AT_TARGET = BasePose(0.0, 0.0, 0.0)


def _plan(t_hit: float, base_xy=(0.0, 0.0), psi=0.0) -> InterceptPlan:
    n = np.array([1.0, 0.0, 0.0])
    return InterceptPlan(
        t_plan_s=0.0, t_hit_s=t_hit, p_world_hit=np.array([0.3, -0.7, 0.95]), v_world_hit=np.array([-8.0, 0, 0]),
        p_world_base_des=np.array([*base_xy, 0.0]), psi_des_rad=psi, base_height_m=0.79, d_swing_world=n,
        n_world_racket=n, R_world_racket=np.eye(3), racket_speed_mps=8.0, v_world_out=np.array([15.0, 0, 3]),
        mode=SwingPhase.APPROACH, valid=True,
    )  # fmt: skip


def _run(script, t_end, pose=lambda t: AT_TARGET, estop=lambda t: False):
    """Step the machine every DT; script(t) gives the plan. Returns (entry time per phase, all events)."""
    sm = SwingStateMachine(CFG)
    entered, events = {}, []
    for i in range(int(round(t_end / DT)) + 1):
        t = i * DT
        status, ev = sm.step(t, script(t), pose(t), estop=estop(t))
        for e in ev:
            entered.setdefault(e.to_phase, e.t_s)
            assert e.from_phase != e.to_phase and e.reason
        events += ev
        assert 0.0 <= status.progress <= 1.0
    return entered, events, sm


def test_full_cycle_contact_midpoint_lands_on_t_hit():
    t_hit = 1.0
    entered, events, sm = _run(lambda t: _plan(t_hit), 2.5)
    order = [e.to_phase for e in events]
    assert order == [SwingPhase.APPROACH, SwingPhase.COCK, SwingPhase.CONTACT, SwingPhase.FOLLOW_THROUGH,
                     SwingPhase.RECOVER, SwingPhase.READY]  # fmt: skip
    # Commit as soon as t_hit - now <= lead time, i.e. within one step after t_hit - lead.
    assert 0.0 <= entered[SwingPhase.COCK] - (t_hit - CFG.lead_time_s) < DT + 1e-9
    mid = 0.5 * (entered[SwingPhase.CONTACT] + entered[SwingPhase.FOLLOW_THROUGH])
    assert abs(mid - t_hit) <= DT
    assert sm.timeline.t_contact_s == t_hit


def test_no_commit_until_base_within_tolerance():
    t_hit = 1.2
    far = BasePose(1.0, 0.0, 0.0)
    # Arrives after the nominal commit time t_hit - lead_time_s, before the last-chance commit.
    arrive_at = t_hit - CFG.forward_swing_s - CFG.min_backswing_s - CFG.last_chance_margin_s - 0.05
    assert t_hit - CFG.lead_time_s < arrive_at
    entered, _, _ = _run(lambda t: _plan(t_hit), 2.0, pose=lambda t: far if t < arrive_at else AT_TARGET)
    assert abs(entered[SwingPhase.COCK] - arrive_at) < 1e-9
    # The late commit still makes contact at t_hit: CONTACT spans t_hit +/- forward_swing_s.
    assert abs(entered[SwingPhase.CONTACT] - (t_hit - CFG.forward_swing_s)) <= DT


def test_plan_lost_during_approach_waits_then_times_out():
    entered, events, _ = _run(lambda t: _plan(2.0) if t < 0.3 else None, 1.5)
    assert SwingPhase.COCK not in entered
    # Still APPROACH within the timeout, READY right after it.
    assert abs(entered[SwingPhase.READY] - (0.3 - DT + CFG.approach_timeout_s)) <= DT + 1e-9
    assert [e.to_phase for e in events] == [SwingPhase.APPROACH, SwingPhase.READY]


def test_plan_lost_during_swing_finishes_the_swing():
    t_hit = 1.0
    lost_at = t_hit - CFG.lead_time_s + 0.05  # just after the commit
    entered, events, _ = _run(lambda t: _plan(t_hit) if t < lost_at else None, 2.5)
    assert [e.to_phase for e in events][1:] == [SwingPhase.COCK, SwingPhase.CONTACT, SwingPhase.FOLLOW_THROUGH,
                                                 SwingPhase.RECOVER, SwingPhase.READY]  # fmt: skip
    assert abs(0.5 * (entered[SwingPhase.CONTACT] + entered[SwingPhase.FOLLOW_THROUGH]) - t_hit) <= DT


def test_small_t_hit_refinement_during_cock_retimes_contact():
    entered, _, sm = _run(lambda t: _plan(1.0 if t < 0.7 else 1.03), 2.5)
    assert abs(0.5 * (entered[SwingPhase.CONTACT] + entered[SwingPhase.FOLLOW_THROUGH]) - 1.03) <= DT


def _hit_point_script(t):
    plan = _plan(1.0)
    if t >= 0.85:  # a refinement during the forward swing (CONTACT spans 0.8-1.2 s)
        plan = InterceptPlan(**{**plan.__dict__, "p_world_hit": np.array([0.3, -0.7, 1.05])})
    return plan


def test_contact_geometry_is_frozen_during_the_forward_swing_unless_asked():
    import dataclasses

    for refine, z in ((False, 0.95), (True, 1.05)):
        sm = SwingStateMachine(dataclasses.replace(CFG, refine_in_contact=refine))
        for i in range(96):
            status, _ = sm.step(i * DT, _hit_point_script(i * DT), AT_TARGET)
        assert status.phase == SwingPhase.CONTACT
        assert status.committed_plan.p_world_hit[2] == z


def test_estop_interrupts_and_release_returns_to_ready():
    t_hit = 1.0
    entered, events, _ = _run(lambda t: _plan(t_hit), 1.5, estop=lambda t: 0.9 <= t < 1.0)
    assert entered[SwingPhase.STOPPED] == 0.9
    assert SwingPhase.FOLLOW_THROUGH not in entered  # swing aborted only by the e-stop
    assert any(e.from_phase == SwingPhase.STOPPED and e.to_phase == SwingPhase.READY for e in events)


def test_same_ball_is_not_chased_again_after_contact():
    # The plan for the ball just hit lingers after the swing: READY must not re-enter APPROACH for it.
    entered, events, _ = _run(lambda t: _plan(1.0), 3.0)
    assert [e.to_phase for e in events].count(SwingPhase.APPROACH) == 1


def test_paper_modes():
    assert SwingPhase.CONTACT.paper_mode == "SWING" and SwingPhase.APPROACH.paper_mode == "APPROACH"
    assert math.isclose(CFG.lead_time_s, CFG.backswing_s + CFG.forward_swing_s)


def test_last_chance_commit_swings_even_with_the_base_short_of_its_target():
    # The base never gets within tolerance; the plan is valid (the arm covers the gap), so the swing
    # still starts at the last moment that leaves the minimum backswing, and contact stays on t_hit.
    t_hit = 1.2
    short = BasePose(0.5, 0.0, 0.0)
    entered, _, sm = _run(lambda t: _plan(t_hit), 2.0, pose=lambda t: short)
    latest = t_hit - CFG.forward_swing_s - CFG.min_backswing_s - CFG.last_chance_margin_s
    assert latest - DT - 1e-9 <= entered[SwingPhase.COCK] <= latest + 1e-9
    assert sm.timeline.t_contact_s == t_hit
