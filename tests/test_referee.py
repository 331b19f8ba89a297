"""Referee classification on hand-built trajectories."""
from __future__ import annotations

import numpy as np

from pipeline.court import Court
from sim.referee import OnlineReferee, TrialRecord, classify_trial

COURT = Court()


def _ballistic(p0, v0, t0, t1, dt=0.01):
    """Vacuum parabola samples (enough for the referee, which only reads positions)."""
    ts = np.arange(t0, t1, dt)
    g = np.array([0.0, 0.0, -9.81])
    return list(ts), [np.asarray(p0) + np.asarray(v0) * (t - t0) + 0.5 * g * (t - t0) ** 2 for t in ts]


def _incoming_then_outgoing(v_out, t_end=3.0):
    """Ball comes in to the robot at t = 1 s (x ~ 0.5 m, z 1 m) and is hit back with v_out."""
    t_in, p_in = _ballistic([12.0, 0.0, 1.5], [-11.5, 0.0, 4.4], 0.0, 1.0)
    p_hit = p_in[-1]
    t_out, p_out = _ballistic(p_hit, v_out, 1.0, t_end)
    rec = TrialRecord(t_s=t_in + t_out, p_world_ball=p_in + p_out, racket_contact_t_s=[1.0],
                      plan_valid_t_s=0.2, swing_start_t_s=0.6)
    # First landing after the hit: where z crosses the radius.
    for t, p in zip(t_out, p_out):
        if p[2] <= 0.0335 and t > 1.05:
            rec.floor_contacts.append((t, np.array([p[0], p[1], 0.0])))
            break
    return rec


def test_deep_return_is_a_return():
    rec = _incoming_then_outgoing([17.0, 0.3, 4.0])
    v = classify_trial(rec, COURT)
    assert v.hit and v.returned and v.reason is None
    assert COURT.net_x_m < v.p_landing_world[0] < COURT.length_m


def test_long_ball_is_out():
    rec = _incoming_then_outgoing([26.0, 0.0, 5.0])
    v = classify_trial(rec, COURT)
    assert v.hit and not v.returned and v.reason == "out"
    assert v.p_landing_world[0] > COURT.length_m


def test_wide_ball_is_out():
    rec = _incoming_then_outgoing([16.0, 4.5, 4.0])
    v = classify_trial(rec, COURT)
    assert v.reason == "out" and abs(v.p_landing_world[1]) > COURT.singles_width_m / 2


def test_low_shot_into_the_net():
    rec = _incoming_then_outgoing([12.0, 0.0, -1.0])
    assert classify_trial(rec, COURT).reason == "into_net"


def test_net_contact_after_hit_is_into_net():
    rec = _incoming_then_outgoing([17.0, 0.0, 4.0])
    rec.net_contact_t_s.append(1.5)
    assert classify_trial(rec, COURT).reason == "into_net"


def test_misses_without_contact_get_their_reason():
    t, p = _ballistic([12.0, 0.0, 1.5], [-11.5, 0.0, 4.4], 0.0, 1.6)
    base = dict(t_s=t, p_world_ball=p)
    assert classify_trial(TrialRecord(**base), COURT).reason == "no_valid_plan"
    assert classify_trial(TrialRecord(**base, plan_valid_t_s=0.3), COURT).reason == "late"
    assert classify_trial(TrialRecord(**base, plan_valid_t_s=0.3, swing_start_t_s=0.7), COURT).reason == "swung_and_missed"
    # Swinging only after the ball has gone past the robot is late.
    assert classify_trial(TrialRecord(**base, plan_valid_t_s=0.3, swing_start_t_s=1.5), COURT).reason == "late"


class _Contact:
    def __init__(self, t_s, geom, p=(0.0, 0.0, 0.0)):
        self.t_s, self.geom, self.p_world = t_s, geom, np.array(p)


def test_online_referee_decides_after_landing():
    ref = OnlineReferee(("racket_strings",), ("net_0",), "floor", np.zeros(3))
    ref.observe(0.9, np.array([0.5, 0, 1.0]), [], plan_valid=True, swing_active=True)
    assert not ref.decided()
    ref.observe(1.0, np.array([0.5, 0, 1.0]), [_Contact(1.0, "racket_strings")], True, True)
    ref.observe(1.5, np.array([12.5, 0, 2.0]), [], True, True)
    assert not ref.decided()
    ref.observe(2.0, np.array([19.0, 0, 0.03]), [_Contact(2.0, "floor", (19.0, 0.5, 0.0))], True, True)
    assert ref.decided()
    v = ref.verdict()
    assert v.hit and v.returned and v.t_hit_s == 1.0


def test_a_fall_is_a_miss_with_reason_fell_and_ends_the_trial():
    from sim.referee import MISS_REASONS, OnlineReferee

    assert "fell" in MISS_REASONS
    ref = OnlineReferee(("racket",), ("net",), "floor", np.zeros(3))
    ref.observe(0.1, np.array([5.0, 0.0, 1.0]), [], True, False)
    assert not ref.decided()
    ref.observe_fall(0.15)
    assert ref.decided()
    v = ref.verdict()
    assert (v.hit, v.returned, v.reason) == (False, False, "fell")


def test_falls_are_counted_in_the_summary():
    from sim.evaluation import TrialResult, summarize
    from sim.referee import Verdict

    from sim.ball_machine import explicit_launch

    launch = explicit_launch([-11.0, 0.0, 1.0], [10.0, 0.0, 2.0])
    fell = TrialResult(index=0, launch=launch, verdict=Verdict(hit=False, returned=False, reason="fell", t_hit_s=None,
                       p_landing_world=None), sim_time_s=1.0, wall_time_s=1.0, measurements=3, lateral_offset_m=0.0, fell=True)  # fmt: skip
    ok = TrialResult(index=1, launch=launch, verdict=Verdict(hit=False, returned=False, reason="late", t_hit_s=None,
                     p_landing_world=None), sim_time_s=1.0, wall_time_s=1.0, measurements=3, lateral_offset_m=0.0)  # fmt: skip
    s = summarize([fell, ok])
    assert s["falls"] == 1 and s["miss_reasons"]["fell"] == 1 and s["miss_reasons"]["late"] == 1
