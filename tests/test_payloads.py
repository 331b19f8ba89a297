"""The recorded MCAP payloads, built by pure functions from pipeline objects."""
from types import SimpleNamespace

import numpy as np

from cyboracket_console.runtime import payloads as P
from pipeline.sonic.safety import safe_hold_message


def test_prediction_payload_thins_the_rollout_from_its_start_and_keeps_the_crossings():
    p_world = np.column_stack([np.linspace(10.0, 0.0, 201), np.zeros(201), np.linspace(1.0, 0.2, 201)])  # (201, 3)
    crossing = SimpleNamespace(p_world=np.array([2.0, 0.0, 0.9]))
    pred = SimpleNamespace(p_world=p_world, crossings=[crossing], landing=None)
    out = P.prediction_payload(pred, SimpleNamespace(ok=False, reasons=("sigma",)), max_points=20)
    traj = out["trajectory_world"]
    assert 20 <= len(traj) <= 21 and np.array_equal(traj[0], p_world[0])
    assert out["crossings"] == [crossing.p_world] and out["landing_world"] is None
    assert out["export_ok"] is False and out["export_reasons"] == ["sigma"]


def test_planner_payload_holds_what_went_to_sonic():
    hold = safe_hold_message((0.0, 1.0, 0.0))
    out = P.planner_payload(hold, latency_ms=7.5)
    assert out["mode"] == 0 and out["latency_ms"] == 7.5
    np.testing.assert_allclose(out["facing"], [0.0, 1.0, 0.0])
    assert set(out) == {"mode", "movement", "facing", "speed", "height", "vr_position", "vr_orientation", "latency_ms"}


def test_trial_payload_keeps_exactly_the_outcome_fields():
    event = {"event": "outcome", "t_s": 3.0, "index": 4, "outcome": "return", "hit": True, "returned": True,
             "reason": None, "launch": {"v_world": [-14.0, 0.0, 2.0]}, "timed_out": False}  # fmt: skip
    assert set(P.trial_payload(event)) == set(P.TRIAL_KEYS)
