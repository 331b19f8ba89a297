"""Rollout and export gate against closed-form and RK4 physics."""
import numpy as np
import pytest

from pipeline.estimation.dynamics import BallModel
from pipeline.estimation.prediction import PredictionConfig, export_gate, rollout
from pipeline.frames import make_transform, rot_z
from tests.physics_reference import rk4_trajectory


def test_drag_free_crossings_match_closed_form_parabola():
    model = BallModel(k2_per_m=0.0)
    cfg = PredictionConfig(hit_height_m=1.0, horizon_s=1.5)
    g = model.gravity_mps2
    p0, v0 = np.array([10.0, 0.0, 0.5]), np.array([-8.0, 1.0, 6.0])
    pred = rollout(2.0, np.concatenate([p0, v0]), model, cfg)
    # z(t) = 0.5 + 6 t - g t^2 / 2 = 1.0 -> two roots, ascending then descending.
    roots = np.sort(np.roots([-0.5 * g, 6.0, -0.5]))
    assert len(pred.crossings) >= 2
    for crossing, t_rel in zip(pred.crossings[:2], roots):
        assert crossing.t_s == pytest.approx(2.0 + t_rel, abs=1e-9)
        np.testing.assert_allclose(crossing.p_world[:2], p0[:2] + v0[:2] * t_rel, atol=1e-9)
        assert crossing.v_world[2] == pytest.approx(6.0 - g * t_rel, abs=1e-9)
        assert not crossing.after_bounce
    assert not pred.crossings[0].descending and pred.crossings[1].descending


def test_post_bounce_crossing_matches_rk4_with_bounce():
    model = BallModel()
    cfg = PredictionConfig(hit_height_m=0.9, horizon_s=1.5, dt_s=0.005)
    x0 = np.array([12.0, 0.3, 1.4, -16.0, -0.2, -5.0])
    pred = rollout(0.0, x0, model, cfg)
    bounce = (model.bounce_height_m, model.restitution, model.bounce_friction, model.grip_ratio)
    ts, ref = rk4_trajectory(x0, 1.5, k2=model.k2_per_m, h=1e-4, bounce=bounce)
    after = [c for c in pred.crossings if c.after_bounce]
    assert after, "the ball must rise through the hit plane after the bounce"
    # Reference crossing: first post-bounce sample pair around z0 going up.
    t_bounce = pred.landing.t_s
    k = next(i for i in range(1, len(ts)) if ts[i] > t_bounce and ref[i - 1, 2] < 0.9 <= ref[i, 2])
    assert after[0].t_s == pytest.approx(ts[k], abs=0.005)
    np.testing.assert_allclose(after[0].p_world, ref[k, :3], atol=0.03)
    assert pred.landing.p_world[2] == pytest.approx(model.bounce_height_m)
    kb = next(i for i in range(1, len(ts)) if ref[i, 5] > 0 and ref[i - 1, 5] < 0)
    assert pred.landing.t_s == pytest.approx(ts[kb], abs=0.002)


def test_export_gate_reports_each_failed_reason():
    model = BallModel()
    cfg = PredictionConfig()
    x0 = np.array([8.0, 0.0, 1.2, -12.0, 0.0, 1.0])
    pred = rollout(0.0, x0, model, cfg)
    T_world_base = make_transform(np.eye(3), np.array([0.0, 0.0, 0.79]))
    ok = export_gate(pred, 0.01**2 * np.eye(3), 0.0, T_world_base, cfg)
    assert ok.ok and ok.crossing is pred.crossings[0]
    uncertain = export_gate(pred, 1.0 * np.eye(3), 0.0, T_world_base, cfg)
    assert not uncertain.ok and any(r.startswith("covariance") for r in uncertain.reasons)
    late = export_gate(pred, 0.01**2 * np.eye(3), -5.0, T_world_base, cfg)
    assert any(r.startswith("timing") for r in late.reasons)
    far_robot = make_transform(rot_z(np.pi / 2), np.array([0.0, 20.0, 0.79]))
    away = export_gate(pred, 0.01**2 * np.eye(3), 0.0, far_robot, cfg)
    assert any(r.startswith("workspace") for r in away.reasons)


def test_no_crossing_is_reported():
    model = BallModel()
    pred = rollout(0.0, np.array([5.0, 0.0, 0.5, -3.0, 0.0, 0.0]), model, PredictionConfig(hit_height_m=1.5))
    decision = export_gate(pred, 0.01 * np.eye(3), 0.0, np.eye(4), PredictionConfig(hit_height_m=1.5))
    assert not decision.ok and "no crossing" in decision.reasons[-1]
