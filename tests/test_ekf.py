"""EKF against physics it did not write: parabola, RK4 drag, NEES consistency, gating, bounce, SPD."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import chi2

from pipeline.estimation.dynamics import BallModel, process_noise, propagate
from pipeline.estimation.ekf import BallFilter, EkfConfig, chi2_gate_threshold, predict, update
from tests.physics_reference import rk4_trajectory


def test_gate_threshold_is_the_chi_square_quantile():
    assert chi2_gate_threshold(0.95) == pytest.approx(7.8147, abs=1e-3)
    assert chi2_gate_threshold(0.99) == pytest.approx(11.345, abs=1e-3)


def test_drag_free_filter_tracks_closed_form_parabola():
    model = BallModel(k2_per_m=0.0)
    cfg = EkfConfig(model=model, accel_psd=0.01)
    p0, v0, g = np.array([20.0, 1.0, 1.2]), np.array([-15.0, -0.5, 4.0]), model.gravity_mps2
    rng = np.random.default_rng(1)
    filt = BallFilter(cfg)
    ts = np.arange(0, 0.6, 0.01)
    for t in ts:
        truth = p0 + v0 * t + 0.5 * np.array([0, 0, -g]) * t * t
        filt.step(t, truth + rng.normal(0, 0.005, 3), 0.005**2 * np.eye(3))
    est = filt.estimate()
    t = ts[-1]
    np.testing.assert_allclose(est.p_world, p0 + v0 * t + 0.5 * np.array([0, 0, -g]) * t * t, atol=0.01)
    np.testing.assert_allclose(est.v_world, v0 + np.array([0, 0, -g]) * t, atol=0.1)


def test_paper_step_converges_to_fine_rk4_with_drag():
    """The paper's discrete step is first order: error vs RK4 is small and halves with dt."""
    model = BallModel()
    x0 = np.array([22.0, 0.0, 1.0, -20.0, 0.5, 5.0])
    _, ref = rk4_trajectory(x0, 1.0, k2=model.k2_per_m, h=1e-4)
    errors = []
    for dt in (0.01, 0.005):
        x = x0.copy()
        for _ in range(int(round(1.0 / dt))):
            x, _, _ = propagate(x, dt, model, with_jacobian=False)
        errors.append(np.linalg.norm(x[:3] - ref[-1, :3]))
    assert errors[0] < 0.015  # 1.5 cm after a full second of flight at 100 Hz
    assert errors[1] == pytest.approx(errors[0] / 2, rel=0.15)


def test_monte_carlo_nees_inside_chi_square_band():
    """Truth drawn from the paper's model (spin off) and its noise: mean NEES must be ~ dim(x) = 6."""
    model = BallModel()
    cfg = EkfConfig(model=model, spin=False, accel_psd=0.5, init_vel_sigma_floor_mps=0.0, gate_confidence=0.99999)
    rng = np.random.default_rng(7)
    runs, steps, dt, sigma = 150, 40, 0.01, 0.02
    R = sigma**2 * np.eye(3)
    Q = process_noise(dt, cfg.accel_psd)
    Lq = np.linalg.cholesky(Q)
    nees = []
    for _ in range(runs):
        x = np.array([20.0, rng.uniform(-1, 1), 2.0, -15.0, rng.uniform(-1, 1), 6.0])
        filt = BallFilter(cfg)
        for k in range(steps):
            filt.step(k * dt, x[:3] + rng.normal(0, sigma, 3), R)
            if k < steps - 1:
                x, _, _ = propagate(x, dt, model, with_jacobian=False)
                x = x + Lq @ rng.normal(size=6)
        est = filt.estimate()
        err = x - est.x
        nees.append(err @ np.linalg.solve(est.P, err))
    lo, hi = chi2.ppf([0.025, 0.975], 6 * runs) / runs
    assert lo <= np.mean(nees) <= hi, (np.mean(nees), lo, hi)


def test_outliers_one_metre_off_are_rejected_and_true_points_kept():
    model = BallModel()
    filt = BallFilter(EkfConfig(model=model))
    rng = np.random.default_rng(3)
    x = np.array([18.0, 0.0, 1.5, -16.0, 0.3, 3.0])
    outcomes = {"true_kept": 0, "true_total": 0, "outlier_rejected": 0, "outlier_total": 0}
    for k in range(80):
        t = k * 0.01
        if k > 10 and k % 7 == 0:
            direction = rng.normal(size=3)
            z = x[:3] + direction / np.linalg.norm(direction) * 1.0
            res = filt.step(t, z, 0.02**2 * np.eye(3))
            outcomes["outlier_total"] += 1
            outcomes["outlier_rejected"] += int(not res.accepted)
        else:
            res = filt.step(t, x[:3] + rng.normal(0, 0.02, 3), 0.02**2 * np.eye(3))
            if k > 1:
                outcomes["true_total"] += 1
                outcomes["true_kept"] += int(res.accepted)
        x, _, _ = propagate(x, 0.01, model, with_jacobian=False)
    assert outcomes["outlier_rejected"] == outcomes["outlier_total"]
    assert outcomes["true_kept"] >= outcomes["true_total"] - 1


def test_filter_crosses_a_bounce_and_recovers_upward_velocity():
    model = BallModel()
    filt = BallFilter(EkfConfig(model=model))
    x0 = np.array([10.0, 0.0, 1.0, -10.0, 0.0, -2.0])
    bounce = (model.bounce_height_m, model.restitution, model.bounce_friction, model.grip_ratio)
    ts, ref = rk4_trajectory(x0, 0.6, k2=model.k2_per_m, h=1e-4, bounce=bounce)
    rng = np.random.default_rng(5)
    for k in range(0, len(ts), 100):  # 100 Hz measurements
        filt.step(ts[k], ref[k, :3] + rng.normal(0, 0.01, 3), 0.01**2 * np.eye(3))
    est = filt.estimate()
    assert filt.counters["bounces"] >= 1
    assert est.v_world[2] == pytest.approx(ref[k, 5], abs=0.3)
    np.testing.assert_allclose(est.p_world, ref[k, :3], atol=0.03)


def test_reset_after_gap_and_after_repeated_rejections():
    cfg = EkfConfig(reset_gap_s=0.2, max_consecutive_rejections=3)
    filt = BallFilter(cfg)
    filt.step(0.0, np.array([5.0, 0, 1]))
    filt.step(0.01, np.array([4.9, 0, 1]))
    assert filt.initialised
    first_track = filt.estimate().track_id
    assert filt.step(0.5, np.array([0.0, 3.0, 1.0])).reason == "pending_init"  # gap -> new track
    filt.step(0.51, np.array([0.0, 2.9, 1.0]))
    assert filt.estimate().track_id == first_track + 1
    reasons = [filt.step(0.52 + 0.01 * i, np.array([9.0, -3.0, 2.0])).reason for i in range(3)]
    assert reasons == ["gated", "gated", "reset"]


def test_invalid_measurements_are_counted_not_applied():
    filt = BallFilter()
    filt.step(0.0, np.array([5.0, 0, 1]))
    filt.step(0.01, np.array([4.9, 0, 1]))
    before = filt.estimate()
    assert filt.step(0.02, np.array([np.nan, 0, 1])).reason == "invalid"
    assert filt.step(0.0, np.array([4.0, 0, 1])).reason == "invalid"  # time backwards
    assert filt.step(0.02, np.array([4.8, 0, 1]), -np.eye(3)).reason == "invalid"  # not PD
    np.testing.assert_array_equal(filt.estimate().x, before.x)
    assert filt.counters["invalid"] == 3


spd_matrix = st.lists(st.floats(-1, 1), min_size=36, max_size=36).map(
    lambda a: (lambda M: M @ M.T + 1e-4 * np.eye(6))(np.array(a).reshape(6, 6))
)


@settings(max_examples=60, deadline=None)
@given(
    spd_matrix,
    st.lists(st.floats(-30, 30), min_size=3, max_size=3),
    st.floats(1e-3, 0.05),
    st.floats(1e-3, 0.5),
    st.lists(st.floats(-2, 2), min_size=3, max_size=3),
)
def test_covariance_stays_symmetric_positive_definite(P, v, dt, meas_sigma, offset):
    x = np.array([5.0, 0.0, 1.0, *v])
    cfg = EkfConfig()
    pr = predict(x, P, dt, cfg)
    R = meas_sigma**2 * np.eye(3)
    post = update(pr.x, pr.P, pr.x[:3] + np.array(offset), R)
    for M in (pr.P, post.P):
        np.testing.assert_allclose(M, M.T, atol=1e-12)
        assert np.linalg.eigvalsh(M)[0] > 0
    # An update can only shrink the position uncertainty.
    assert np.trace(post.P[:3, :3]) <= np.trace(pr.P[:3, :3]) + 1e-12
