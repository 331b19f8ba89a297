"""Ball flight model: Jacobians against finite differences, bounce map, process noise."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.estimation.dynamics import (
    BallModel,
    ball_acceleration,
    bounce_velocity,
    process_noise,
    propagate,
    step_jacobian,
    step_state,
)

MODEL = BallModel()


def numeric_jacobian(fn, x, eps=1e-6):
    J = np.zeros((6, 6))
    for i in range(6):
        d = np.zeros(6)
        d[i] = eps
        J[:, i] = (fn(x + d) - fn(x - d)) / (2 * eps)
    return J


def test_acceleration_matches_reference_numbers():
    # REFERENCE_NUMBERS: drag deceleration about 1.9 m/s^2 at 10 m/s and 7.4 at 20 m/s.
    for speed, expected in [(10.0, 1.86), (20.0, 7.44)]:
        a = ball_acceleration(np.array([speed, 0.0, 0.0]), MODEL)
        assert a[0] == pytest.approx(-expected, abs=0.05)
        assert a[2] == pytest.approx(-MODEL.gravity_mps2)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-25, 25), min_size=3, max_size=3),
    st.floats(0.001, 0.05),
)
def test_step_jacobian_matches_finite_differences(v, dt):
    x = np.array([1.0, 2.0, 3.0, *v])
    F = step_jacobian(x, dt, MODEL)
    F_num = numeric_jacobian(lambda s: step_state(s, dt, MODEL), x)
    np.testing.assert_allclose(F, F_num, atol=1e-6)
    _, F_prop, bounced = propagate(x, dt, MODEL)
    assert not bounced
    np.testing.assert_allclose(F_prop, F_num, atol=1e-6)


def test_bounce_step_jacobian_includes_contact_time_sensitivity():
    x = np.array([0.0, 0.0, 0.06, 12.0, 1.0, -7.0])
    _, F, bounced = propagate(x, 0.01, MODEL)
    assert bounced
    F_num = numeric_jacobian(lambda s: propagate(s, 0.01, MODEL, with_jacobian=False)[0], x, eps=1e-7)
    # Without the saltation term the d p_z / d p_z entry would be +1 instead of about -e.
    np.testing.assert_allclose(F, F_num, atol=1e-2)
    assert F[2, 2] < 0


def test_bounce_reverses_and_scales_vertical_speed():
    v = bounce_velocity(np.array([10.0, 0.0, -8.0]), MODEL)
    assert v[2] == pytest.approx(MODEL.restitution * 8.0)
    # Slide: 10 - 0.6 * 1.75 * 8 = 1.6 < grip 6.0, so the ball grips and keeps 60 %.
    assert v[0] == pytest.approx(6.0)
    slow_drop = bounce_velocity(np.array([10.0, 0.0, -1.0]), MODEL)
    assert slow_drop[0] == pytest.approx(10.0 - 0.6 * 1.75 * 1.0)


def test_process_noise_is_symmetric_positive_definite():
    Q = process_noise(0.01, 0.5)
    np.testing.assert_allclose(Q, Q.T)
    assert np.linalg.eigvalsh(Q)[0] > 0
    assert not Q.flags.writeable


def test_invalid_model_parameters_raise():
    with pytest.raises(ValueError, match="restitution"):
        BallModel(restitution=1.2)
    with pytest.raises(ValueError, match="drag"):
        BallModel(k2_per_m=-0.1)
