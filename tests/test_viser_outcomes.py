"""Per-ball outcome in the console: the label's words and place, the recent-balls list, old balls' points cleared."""
from __future__ import annotations

import dataclasses
import socket

import numpy as np
import pytest

from cyboracket_console.runtime.snapshot import BallView, PlanView, SessionStats
from cyboracket_console.viser_app.outcomes import OutcomeTracker, outcome_label, outcome_name, recent_balls_markdown
from pipeline.planning.plan import NoPlan
from tests.fakes_runtime import FakeRuntime


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _snap(base, *, trials=0, outcome=None, measured=(), t_s=0.0, plan=None, truth=None):
    ball = BallView(measured_world=np.asarray(measured, dtype=float).reshape(-1, 3), rejected_world=np.zeros((0, 3)),
                    p_world=np.asarray(measured[-1], dtype=float) if len(measured) else None, v_world=None, P_pos=None,
                    confidence=0.9, mahalanobis_sq=np.zeros(0), truth_world=truth)  # fmt: skip
    return dataclasses.replace(base, seq=base.seq + int(t_s * 1000) + trials, t_s=t_s, ball=ball,
                               plans=PlanView(current=plan, fallback=None),
                               stats=SessionStats(trials=trials, last_outcome=outcome))  # fmt: skip


def test_outcome_words_follow_the_referee():
    # sim/referee.py: a return has no reason; misses carry one of MISS_REASONS
    assert outcome_name({"hit": True, "returned": True, "reason": None}) == "return"
    assert outcome_label({"outcome": "into_net", "hit": True, "returned": False, "reason": "into_net"}) == "net"
    reason = "t_hit - now = 0.080 s outside the reaction window [0.25, 1.20] s"
    assert outcome_label({"outcome": "no_valid_plan", "reason": "no_valid_plan"}, reason) == f"no valid plan: {reason}"
    assert outcome_label({"outcome": "late", "reason": "late"}) == "late"
    long = outcome_label({"outcome": "no_valid_plan"}, "x" * 300)
    assert len(long) <= 96 and long.endswith("...")


def test_label_sits_at_the_landing_and_old_points_are_cleared():
    base = FakeRuntime().snapshot()
    tr = OutcomeTracker()
    pts = [(8.0, 0.1, 1.2), (6.0, 0.1, 1.1), (4.0, 0.1, 1.0)]
    assert tr.update(_snap(base, measured=pts, t_s=0.1)) is None
    assert len(tr.fresh(pts)) == 3 and not tr.label_visible
    # a return that landed at (14.2, -1.5) in the opponent's court: the label goes there, on the court
    ev = {"index": 0, "outcome": "return", "hit": True, "returned": True, "reason": None, "t_hit_s": 0.9,
          "p_landing_world": [14.2, -1.5], "t_s": 2.0}  # fmt: skip
    ended = tr.update(_snap(base, trials=1, outcome=ev, measured=pts, t_s=2.0))
    assert ended is not None and ended.label == "return" and ended.number == 1
    np.testing.assert_allclose(ended.p_world_anchor, [14.2, -1.5, 0.0])
    assert tr.label_visible
    assert len(tr.fresh(pts)) == 0  # the finished ball's measurements are history
    # the same outcome seen again (a later snapshot) is not a second ball
    assert tr.update(_snap(base, trials=1, outcome=ev, measured=pts, t_s=2.1)) is None and tr.label_visible
    # the next ball's first measurement: the old label goes, its point is drawn, the old ones stay hidden
    new = pts + [(20.0, 0.0, 1.0)]
    tr.update(_snap(base, trials=1, outcome=ev, measured=new, t_s=3.0))
    assert not tr.label_visible
    np.testing.assert_allclose(tr.fresh(new), [[20.0, 0.0, 1.0]])


def test_a_miss_without_plan_says_why_at_the_planned_or_estimated_point():
    base = FakeRuntime().snapshot()
    tr = OutcomeTracker()
    refusal = "t_hit - now = 0.080 s outside the reaction window [0.25, 1.20] s"
    no_plan = NoPlan.because(0.3, (refusal,))
    tr.update(_snap(base, measured=[(5.0, 0.2, 1.1)], t_s=0.3, plan=no_plan))
    ev = {"outcome": "no_valid_plan", "hit": False, "returned": False, "reason": "no_valid_plan", "t_hit_s": None,
          "p_landing_world": None}  # fmt: skip
    ended = tr.update(_snap(base, trials=1, outcome=ev, measured=[(5.0, 0.2, 1.1)], t_s=1.0))
    assert ended.label == f"no valid plan: {refusal}"
    np.testing.assert_allclose(ended.p_world_anchor, [5.0, 0.2, 1.1])  # the last estimate
    md = recent_balls_markdown(tr.recent)
    assert "no valid plan" in md and "reaction window" in md


def test_console_draws_the_outcome_label_and_lists_the_ball():
    from cyboracket_console.viser_app.app import ConsoleApp, ConsoleConfig

    rt = FakeRuntime()
    app = ConsoleApp(rt, ConsoleConfig(port=_free_port()))
    try:
        base = rt.snapshot()
        app.scene.update(_snap(base, measured=[(6.0, 0.0, 1.0)], t_s=0.1))
        assert not app.scene.outcome_label.visible
        ev = {"outcome": "into_net", "hit": True, "returned": False, "reason": "into_net", "t_hit_s": 0.8,
              "p_landing_world": [-1.0, 0.5]}  # came down on the robot's side
        snap = _snap(base, trials=1, outcome=ev, measured=[(6.0, 0.0, 1.0)], t_s=1.5)
        app.scene.update(snap)
        label = app.scene.outcome_label
        assert label.visible and label.text == "net"
        np.testing.assert_allclose(label.position[:2], [-1.0, 0.5])
        assert label.position[2] > 0.0  # above the court
        assert app.scene.measured.points[0][2] < -50  # the finished ball's points are hidden
        app.recent_panel.update(snap)
        assert "net" in app.recent_panel.table.content and "into the net" in app.recent_panel.table.content
    finally:
        app.stop()
