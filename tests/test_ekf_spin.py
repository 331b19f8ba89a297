"""EKF on balls it does not already know: courts across the spread, topspin and slice (reference physics).

Trajectories come from tests/spin_reference.py (non-linear lift, spin decay, rigid-body bounce on
the trial's court), never from the estimator's own model.
"""
import numpy as np
import pytest
from scipy.stats import chi2

from pipeline.estimation.bounce import WIDE_COURT_SPREAD
from pipeline.estimation.dynamics import BallModel
from pipeline.estimation.ekf import BallFilter, EkfConfig
from pipeline.estimation.prediction import PredictionConfig, rollout
from tests.physics_reference import rk4_trajectory
from tests.spin_reference import magnus_acceleration, spin_trajectory, topspin

RATE_HZ = 90.0
H_S = 5e-4  # reference step
STRIDE = int(round(1.0 / (RATE_HZ * H_S)))  # reference samples per camera frame (~90 Hz)


def launch(v, rev_per_s=0.0, p=(18.0, 0.2, 1.1)):
    v = np.array(v, dtype=float)
    return np.r_[p, v, topspin(v, rev_per_s) if rev_per_s else np.zeros(3)]


def bounce_index(xs):
    return int(np.argmax(np.r_[False, (xs[1:, 5] > 0) & (xs[:-1, 5] < 0)]))


COURTS = [(0.70, 0.0), (0.70, 0.9), (0.82, 0.0), (0.82, 0.9), (0.76, 0.45), (0.73, 0.2)]


@pytest.mark.parametrize("court", COURTS)
def test_the_true_post_bounce_ball_is_not_gated_out_on_any_court_of_the_spread(court):
    """A steep 16 m/s ball on courts across e 0.70-0.82, mu 0-0.9: every post-bounce frame is accepted.

    The paper's bounce update (fixed 0.3 m/s inflation) gates the truth out on the courts far from
    its own (mu 0: metres per second of horizontal velocity it does not expect).
    """
    ts, xs = spin_trajectory(launch((-16.0, 0.0, -3.0)), 1.3, court=court, h=H_S)
    b = bounce_index(xs)
    rng = np.random.default_rng(11)
    sigma = 0.01
    filt = BallFilter(EkfConfig(court=WIDE_COURT_SPREAD))
    reasons_after = []
    for k in range(0, len(ts), STRIDE):
        step = filt.step(ts[k], xs[k, :3] + rng.normal(0, sigma, 3), sigma**2 * np.eye(3))
        if k > b and xs[k, 5] > 0:
            reasons_after.append(step.reason)
        if k > b and ts[k] - ts[b] > 0.1 and xs[k, 5] > 0:
            break
    assert reasons_after and set(reasons_after) == {"updated"}, reasons_after
    # Re-converged 0.1 s after the bounce: the horizontal velocity within 0.25 m/s of the truth.
    est = filt.estimate()
    np.testing.assert_allclose(est.v_world[:2], xs[k, 3:5], atol=0.25)


def test_the_papers_fixed_bounce_inflation_gates_out_a_frictionless_court():
    """The defect this fixes: with the paper's bounce update the truth on a mu = 0 court is rejected."""
    ts, xs = spin_trajectory(launch((-16.0, 0.0, -3.0)), 1.3, court=(0.70, 0.0), h=H_S)
    b = bounce_index(xs)
    rng = np.random.default_rng(11)
    filt = BallFilter(EkfConfig(spin=False, court=None))
    reasons = [filt.step(ts[k], xs[k, :3] + rng.normal(0, 0.01, 3), 1e-4 * np.eye(3)).reason
               for k in range(0, b + int(0.1 / H_S), STRIDE)]
    assert "gated" in reasons or "reset" in reasons


def test_spin_estimate_points_along_the_true_magnus_acceleration_for_a_topspin_ball():
    x0 = launch((-17.0, 0.5, 2.5), rev_per_s=40.0, p=(20.0, -0.5, 1.0))
    ts, xs = spin_trajectory(x0, 1.0, h=H_S)
    b = bounce_index(xs)
    rng = np.random.default_rng(2)
    sigma = 0.01
    filt = BallFilter(EkfConfig())
    model = filt.config.model
    for k in range(0, b - 2 * STRIDE, STRIDE):
        filt.step(ts[k], xs[k, :3] + rng.normal(0, sigma, 3), sigma**2 * np.eye(3))
    est = filt.estimate()
    assert est.spin_probability > 0.99
    a_est = model.magnus_per_rad * np.cross(est.spin_world, est.v_world)
    a_true = magnus_acceleration(xs[k, 3:6], xs[k, 6:9])
    cosine = a_est @ a_true / (np.linalg.norm(a_est) * np.linalg.norm(a_true))
    assert cosine > 0.95, (a_est, a_true)
    assert np.linalg.norm(a_est) == pytest.approx(np.linalg.norm(a_true), rel=0.3)
    # The observable spin (perpendicular to the flight) is topspin: w_y < 0 for a ball moving -x.
    assert est.spin_world[1] < -100.0


def test_a_flat_ball_is_reported_by_the_spinless_hypothesis():
    ts, xs = spin_trajectory(launch((-17.0, 0.5, 2.5), p=(20.0, -0.5, 1.0)), 1.0, h=H_S)
    b = bounce_index(xs)
    rng = np.random.default_rng(4)
    filt = BallFilter(EkfConfig())
    for k in range(0, b - 2 * STRIDE, STRIDE):
        filt.step(ts[k], xs[k, :3] + rng.normal(0, 0.01, 3), 1e-4 * np.eye(3))
    assert filt.estimate().spin_probability < 0.5
    np.testing.assert_array_equal(filt.estimate().spin_world, np.zeros(3))


def test_nees_on_spinning_balls_lies_in_the_chi_square_interval():
    """Monte Carlo over topspin and slice launches (20-60 rev/s): mean NEES of [p, v] ~ 6.

    Truth from the reference (non-linear lift, spin decay), measurements with known Gaussian noise;
    the consistency is judged before the bounce, 0.4 s into the flight.
    """
    rng = np.random.default_rng(21)
    runs, sigma = 40, 0.015
    nees = []
    for i in range(runs):
        rev = rng.uniform(20, 60) * (1 if i % 2 else -1)
        v = np.array([rng.uniform(-20, -13), rng.uniform(-1, 1), rng.uniform(1.5, 4.0)])
        ts, xs = spin_trajectory(launch(v, rev, p=(22.0, rng.uniform(-1, 1), 1.0)), 0.45, h=H_S)
        filt = BallFilter(EkfConfig())
        for k in range(0, len(ts), STRIDE):
            filt.step(ts[k], xs[k, :3] + rng.normal(0, sigma, 3), sigma**2 * np.eye(3))
        est = filt.estimate()
        err = xs[k, :6] - est.x[:6]
        nees.append(err @ np.linalg.solve(est.P[:6, :6], err))
    lo, hi = chi2.ppf([0.005, 0.995], 6 * runs) / runs
    assert lo <= np.mean(nees) <= hi, (np.mean(nees), lo, hi)


def test_no_spin_is_the_papers_spinless_model():
    """spin=False: a 6-state track, no spin reported, and its rollout is the drag-only flight (RK4)."""
    x0 = launch((-17.0, 0.5, 2.5), rev_per_s=40.0, p=(20.0, -0.5, 1.0))
    ts, xs = spin_trajectory(x0, 0.5, h=H_S)
    filt = BallFilter(EkfConfig(spin=False))
    rng = np.random.default_rng(3)
    for k in range(0, len(ts), STRIDE):
        filt.step(ts[k], xs[k, :3] + rng.normal(0, 0.01, 3), 1e-4 * np.eye(3))
    est = filt.estimate()
    assert est.x.shape == (6,) and est.P.shape == (6, 6)
    assert est.spin_probability == 0.0
    np.testing.assert_array_equal(est.spin_world, np.zeros(3))
    model = BallModel()
    pred = rollout(est.t_s, est.x, model, PredictionConfig(horizon_s=0.3, dt_s=0.001))
    bounce = (model.bounce_height_m, model.restitution, model.bounce_friction, model.grip_ratio)
    _, ref = rk4_trajectory(est.x, 0.3, k2=model.k2_per_m, h=1e-4, bounce=bounce)
    assert pred.bounce_times_s  # the rollout crosses the bounce, with the paper's slide-or-grip map
    np.testing.assert_allclose(pred.p_world[-1], ref[-1, :3], atol=1e-2)


def test_switching_spin_estimation_live_keeps_the_track():
    """Live tuning (set_config) turns spin estimation off and on without dropping the track."""
    ts, xs = spin_trajectory(launch((-15.0, 0.0, 2.0), rev_per_s=30.0), 0.6, h=H_S)
    filt = BallFilter(EkfConfig())
    rng = np.random.default_rng(8)
    steps = list(range(0, len(ts), STRIDE))
    for i, k in enumerate(steps):
        if i == len(steps) // 3:
            filt.set_config(EkfConfig(spin=False))
            assert filt.estimate().x.shape == (6,)
        if i == 2 * len(steps) // 3:
            filt.set_config(EkfConfig())
        res = filt.step(ts[k], xs[k, :3] + rng.normal(0, 0.01, 3), 1e-4 * np.eye(3))
        assert res.reason in ("pending_init", "initialised", "updated"), (i, res.reason)
    assert filt.estimate().track_id == 1
    np.testing.assert_allclose(filt.estimate().p_world, xs[k, :3], atol=0.03)
