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


WINDOW = (0.08, 1.6)  # reaction window [s] the planner can act on


def test_export_gate_reports_each_failed_reason():
    model = BallModel()
    cfg = PredictionConfig()
    x0 = np.array([8.0, 0.0, 1.2, -12.0, 0.0, 1.0])
    pred = rollout(0.0, x0, model, cfg)
    T_world_base = make_transform(np.eye(3), np.array([0.0, 0.0, 0.79]))
    ok = export_gate(pred, 0.01**2 * np.eye(3), 0.0, T_world_base, cfg, WINDOW)
    assert ok.ok and ok.crossing is pred.crossings[0]
    uncertain = export_gate(pred, 1.0 * np.eye(3), 0.0, T_world_base, cfg, WINDOW)
    assert not uncertain.ok and any(r.startswith("covariance") for r in uncertain.reasons)
    late = export_gate(pred, 0.01**2 * np.eye(3), -5.0, T_world_base, cfg, WINDOW)
    assert any(r.startswith("timing") for r in late.reasons)
    far_robot = make_transform(rot_z(np.pi / 2), np.array([0.0, 20.0, 0.79]))
    away = export_gate(pred, 0.01**2 * np.eye(3), 0.0, far_robot, cfg, WINDOW)
    assert any(r.startswith("workspace") for r in away.reasons)


def test_no_crossing_is_reported():
    model = BallModel()
    pred = rollout(0.0, np.array([5.0, 0.0, 0.5, -3.0, 0.0, 0.0]), model, PredictionConfig(hit_height_m=1.5))
    decision = export_gate(pred, 0.01 * np.eye(3), 0.0, np.eye(4), PredictionConfig(hit_height_m=1.5), WINDOW)
    assert not decision.ok and "no crossing" in decision.reasons[-1]


def test_band_of_hit_heights_matches_closed_form_for_every_plane():
    """Drag-free: each plane z_k is crossed where 0.5 + 6 t - g t^2 / 2 = z_k, in time order."""
    model = BallModel(k2_per_m=0.0)
    heights = (0.8, 1.0, 1.2)
    cfg = PredictionConfig(hit_height_m=1.0, extra_hit_heights_m=(0.8, 1.2), horizon_s=1.5)
    assert cfg.hit_heights_m == heights
    g = model.gravity_mps2
    pred = rollout(0.0, np.array([10.0, 0.0, 0.5, -8.0, 1.0, 6.0]), model, cfg)
    pre_bounce = [c for c in pred.crossings if not c.after_bounce]
    expected = sorted((r, z) for z in heights for r in np.roots([-0.5 * g, 6.0, 0.5 - z]))
    assert [c.height_m for c in pre_bounce] == [z for _, z in expected]
    for c, (t_rel, z) in zip(pre_bounce, expected):
        assert c.t_s == pytest.approx(t_rel, abs=1e-9)
        assert c.p_world[2] == z and c.v_world[2] == pytest.approx(6.0 - g * t_rel, abs=1e-9)
    times = [c.t_s for c in pred.crossings]
    assert times == sorted(times)


def test_low_bounce_still_gets_a_lower_plane():
    """A post-bounce apex below z0 crosses no z0, but a lower plane of the band catches it."""
    model = BallModel()
    x0 = np.array([10.0, 0.0, 0.8, -14.0, 0.0, -3.0])
    single = rollout(0.0, x0, model, PredictionConfig(hit_height_m=0.95))
    band = rollout(0.0, x0, model, PredictionConfig(hit_height_m=0.95, extra_hit_heights_m=(0.55, 0.75)))
    assert not [c for c in single.crossings if c.after_bounce]
    low = [c for c in band.crossings if c.after_bounce]
    assert low and {c.height_m for c in low} <= {0.55, 0.75}


def test_no_contact_candidates_after_the_second_bounce():
    # A slow ball dropped from 1.5 m: drag-free it bounces at t = sqrt(2 h / g) and again a bounce
    # period later; every crossing of z0 after the second bounce belongs to a dead ball.
    model = BallModel(k1_per_s=0.0, k2_per_m=0.0)
    cfg = PredictionConfig(hit_height_m=0.3, horizon_s=3.0, dt_s=0.005)
    pred = rollout(0.0, np.array([0.0, 0.0, 1.5, -1.0, 0.0, 0.0]), model, cfg)
    assert len(pred.bounce_times_s) >= 3
    second = pred.bounce_times_s[1]
    assert pred.crossings and all(c.t_s < second for c in pred.crossings)
    assert any(c.after_bounce for c in pred.crossings)  # the crossings between the bounces are kept
    every = rollout(0.0, np.array([0.0, 0.0, 1.5, -1.0, 0.0, 0.0]), model, PredictionConfig(
        hit_height_m=0.3, horizon_s=3.0, dt_s=0.005, playable_bounces=5))  # fmt: skip
    assert any(c.t_s > second for c in every.crossings)


def test_a_ball_that_already_bounced_is_after_its_bounce_and_dead_at_the_next():
    # Rolled out from its post-bounce arc, the ball's next ground contact is its second bounce.
    model = BallModel(k1_per_s=0.0, k2_per_m=0.0)
    cfg = PredictionConfig(hit_height_m=0.3, horizon_s=3.0, dt_s=0.005)
    x = np.array([0.0, 0.0, 0.5, -1.0, 0.0, 2.0])  # rising after a bounce
    fresh = rollout(0.0, x, model, cfg)
    seen = rollout(0.0, x, model, cfg, bounces_so_far=1)
    next_bounce = seen.bounce_times_s[0]
    assert not any(c.after_bounce for c in fresh.crossings if c.t_s < next_bounce)  # what the rollout alone knows
    assert seen.crossings and all(c.after_bounce and c.t_s < next_bounce for c in seen.crossings)
    assert any(c.t_s > next_bounce for c in fresh.crossings)


def test_filter_counts_the_bounces_of_its_track():
    from pipeline.estimation.ekf import BallFilter, EkfConfig

    model = BallModel(k1_per_s=0.0, k2_per_m=0.0)
    f = BallFilter(EkfConfig(model=model))
    g = model.gravity_mps2
    for k in range(31):  # dropped from 0.6 m: the centre reaches the bounce height at about 0.34 s
        t = 0.01 * k
        f.step(t, np.array([0.0, 0.0, 0.6 - 0.5 * g * t * t]), np.eye(3) * 1e-6)
    assert f.predict_to(0.30).bounces == 0
    assert f.predict_to(0.50).bounces == 1  # propagated through the ground contact
