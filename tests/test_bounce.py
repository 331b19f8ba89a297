"""Spin-slip bounce map and the court-spread covariance, against rigid-body impact physics."""
import math

import numpy as np
import pytest

from pipeline.estimation.bounce import WIDE_COURT_SPREAD, CourtSpread, bounce_state, bounce_state_jacobian, court_spread_covariance
from pipeline.estimation.dynamics import BallModel, bounce_velocity

MODEL = BallModel()
R = MODEL.radius_m
# grip 0.6 = 1 / (1 + I / (m r^2)) is a thin shell: I / (m r^2) = 2/3.
INERTIA = (1.0 / MODEL.grip_ratio - 1.0)


def angular_momentum_about_contact(x):
    """L / m about the contact point (0, 0, -r) below the centre: I/m w + r_cp x v, r_cp = (0, 0, r)."""
    v, w = x[3:6], x[6:9]
    return INERTIA * R * R * w + np.cross(np.array([0.0, 0.0, R]), v)


@pytest.mark.parametrize("v", [(10.0, 0.0, -8.0), (10.0, 0.0, -1.0), (-6.0, 3.0, -5.0)])
def test_spinless_ball_follows_the_papers_slide_or_grip_map(v):
    x = np.array([0.0, 0.0, R, *v, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(bounce_state(x, MODEL)[3:6], bounce_velocity(np.array(v), MODEL), atol=1e-12)
    np.testing.assert_allclose(bounce_state(x[:6], MODEL)[3:6], bounce_velocity(np.array(v), MODEL), atol=1e-12)


def test_a_gripping_bounce_rolls_and_keeps_angular_momentum_about_the_contact():
    x = np.array([0.0, 0.0, R, -15.0, 0.0, -10.0, 0.0, 50.0, 0.0])  # slice (backspin), steep enough to grip
    out = bounce_state(x, MODEL)
    # Rolling at exit: the contact point does not slip.
    assert out[3] - R * out[7] == pytest.approx(0.0, abs=1e-9)
    # The friction impulse acts at the contact point: horizontal angular momentum about it is conserved.
    L_in, L_out = angular_momentum_about_contact(x), angular_momentum_about_contact(out)
    np.testing.assert_allclose(L_out[:2], L_in[:2], atol=1e-9)


def test_topspin_keeps_more_horizontal_speed_than_flat_and_slice_grips_and_sits_up():
    v = (-15.0, 0.0, -6.0)
    flat = bounce_state(np.array([0, 0, R, *v, 0, 0, 0.0]), MODEL)
    top = bounce_state(np.array([0, 0, R, *v, 0, -250.0, 0.0]), MODEL)  # top moving forward (-x)
    back = bounce_state(np.array([0, 0, R, *v, 0, 250.0, 0.0]), MODEL)
    assert abs(top[3]) > abs(flat[3]) > abs(back[3])
    assert top[5] == pytest.approx(flat[5]) == pytest.approx(back[5])  # restitution acts on v_z alone


def test_slide_through_the_impact_loses_mu_times_the_normal_impulse():
    x = np.array([0.0, 0.0, R, 20.0, 0.0, -2.0, 0.0, 0.0, 0.0])
    out = bounce_state(x, MODEL, restitution=0.8, friction=0.3)
    assert out[3] == pytest.approx(20.0 - 0.3 * 1.8 * 2.0)
    assert out[5] == pytest.approx(1.6)
    # Spin picked up from the friction impulse: I dw = r m J (topspin for a ball moving +x is w_y > 0).
    assert out[7] == pytest.approx(0.3 * 1.8 * 2.0 / (INERTIA * R))


def test_bounce_jacobian_matches_finite_differences_of_the_map():
    x = np.array([1.0, 2.0, R, -12.0, 1.0, -5.0, 10.0, -150.0, 5.0])
    J = bounce_state_jacobian(x, MODEL)
    for i in range(9):
        d = np.zeros(9)
        d[i] = 1e-4
        col = (bounce_state(x + d, MODEL) - bounce_state(x - d, MODEL)) / 2e-4
        np.testing.assert_allclose(J[:, i], col, atol=1e-4)


def test_court_spread_covariance_covers_every_court_in_the_spread():
    spread = WIDE_COURT_SPREAD
    x = np.array([0.0, 0.0, R, -15.0, 0.5, -6.0])
    C = court_spread_covariance(x, MODEL, spread)
    nominal = bounce_state(x, MODEL)
    Ci = np.linalg.pinv(C[3:6, 3:6] + 0.3**2 * np.eye(3))  # the filter's fixed inflation is added too
    for e in np.linspace(0.70, 0.82, 4):
        for mu in np.linspace(0.0, 0.9, 5):
            d = bounce_state(x, MODEL, e, mu)[3:6] - nominal[3:6]
            # Every court of the spread lies inside the 99.7 % ellipsoid of the bounce covariance.
            assert d @ Ci @ d < 14.2, (e, mu, d)
    # e moves v_z; mu only v_xy: a spread of e alone puts no uncertainty on v_xy for a sliding ball.
    only_e = CourtSpread(restitution_range=(0.70, 0.82), friction_range=(0.0, 0.0))
    C_e = court_spread_covariance(np.array([0.0, 0.0, R, -15.0, 0.0, -1.0]), MODEL, only_e)
    assert C_e[5, 5] > 0 and C_e[4, 4] == pytest.approx(0.0, abs=1e-20)
    # Its v_z variance is the uniform's: (range |v_z|)^2 / 12 within the grid's 10 %.
    assert C_e[5, 5] == pytest.approx((0.12 * 1.0) ** 2 / 12, rel=0.15)


def test_invalid_court_spread_raises():
    with pytest.raises(ValueError, match="restitution_range"):
        CourtSpread(restitution_range=(0.8, 0.7))
    with pytest.raises(ValueError, match="friction_range"):
        CourtSpread(friction_range=(-0.1, 0.5))
    assert math.isfinite(INERTIA)
