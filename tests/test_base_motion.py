"""Tests for pipeline.planning.base_motion: trapezoidal time-optimal base feasibility."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.planning.base_motion import (
    BaseMotionLimits,
    BasePose,
    BaseVelocityEstimator,
    check_base_motion,
    predict_pursuit,
    reachable_pose,
    required_peak_speed,
    trapezoid_distance,
    trapezoid_distance_from_speed,
    trapezoid_time,
    trapezoid_time_from_speed,
)


def _profile_distance(T: float, v_max: float, a_max: float, n: int = 200_001) -> float:
    """Distance covered by the fastest limits-respecting rest-to-rest speed profile of duration T:
    v(t) = min(a t, v_max, a (T - t)), integrated numerically."""
    t = np.linspace(0.0, T, n)
    v = np.minimum(np.minimum(a_max * t, v_max), a_max * (T - t))
    return float(np.trapezoid(v, t))


def test_trapezoid_time_is_the_shortest_feasible_duration():
    for d in (0.3, 1.0, 2.0, 6.0):
        T = trapezoid_time(d, 2.5, 3.0)
        assert abs(_profile_distance(T, 2.5, 3.0) - d) < 1e-6  # the profile covers d exactly ...
        assert _profile_distance(0.99 * T, 2.5, 3.0) < d  # ... and no shorter one can


def test_triangular_and_trapezoidal_branches():
    # 0.75 m at 3 m/s^2 never reaches 2.5 m/s: t = 2 sqrt(d / a) = 1.0 s.
    assert math.isclose(trapezoid_time(0.75, 2.5, 3.0), 1.0)
    # 10 m: t = d / v + v / a.
    assert math.isclose(trapezoid_time(10.0, 2.5, 3.0), 4.0 + 2.5 / 3.0)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 20.0), st.floats(0.5, 7.5), st.floats(0.5, 8.0))
def test_trapezoid_distance_inverts_time(d, v_max, a_max):
    t = trapezoid_time(d, v_max, a_max)
    assert math.isclose(trapezoid_distance(t, v_max, a_max), d, rel_tol=1e-9, abs_tol=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.1, 10.0), st.floats(0.1, 5.0), st.floats(0.5, 8.0))
def test_required_peak_speed_profile_covers_distance_in_time(d, t, a):
    v = required_peak_speed(d, t, a)
    if math.isinf(v):
        assert t * t < 4 * d / a  # even a triangle at a cannot make it
    else:
        assert math.isclose(trapezoid_time(d, v, a), t, rel_tol=1e-6)


def test_check_base_motion_feasibility_and_latency():
    lim = BaseMotionLimits(max_speed_mps=2.5, max_accel_mps2=3.0, max_yaw_rate_radps=2.0, command_latency_s=0.15)
    ok = check_base_motion(BasePose(0, 0, 0), np.array([0.75, 0.0]), 0.0, 1.2, lim)
    assert ok.feasible and math.isclose(ok.t_required_s, 1.15)
    far = check_base_motion(BasePose(0, 0, 0), np.array([0.0, 6.0]), 0.0, 0.3, lim)
    assert not far.feasible and math.isinf(far.required_peak_speed_mps)
    # Rotation can be the bottleneck: pi rad at 2 rad/s, 6 rad/s^2 takes pi/2 + 1/3 s.
    turn = check_base_motion(BasePose(0, 0, 0), np.array([0.0, 0.0]), math.pi - 1e-9, 2.0, lim)
    assert math.isclose(turn.t_rotate_s, math.pi / 2 + 1 / 3, rel_tol=1e-6)


def test_reachable_pose_stops_short_along_the_line():
    lim = BaseMotionLimits(command_latency_s=0.0)
    pose = reachable_pose(BasePose(1.0, 1.0, 0.0), np.array([1.0, 7.0]), 0.0, 1.0, lim)
    assert math.isclose(pose.y_m - 1.0, trapezoid_distance(1.0, lim.max_speed_mps, lim.max_accel_mps2))
    assert math.isclose(pose.x_m, 1.0)


def _simulate_bang_bang(d: float, v0: float, v_max: float, a_max: float, dt: float = 2e-5) -> float:
    """Time for a point on a line, starting at 0 with speed v0, to come to rest at d under |v| <= v_max,
    |a| <= a_max, with the greedy time-optimal law: accelerate towards d unless braking at a_max is needed to
    stop there (independent of the closed form: explicit integration)."""
    x, v, t = 0.0, v0, 0.0
    while t < 60.0:
        e = d - x
        if abs(e) < 2e-4 and abs(v) < a_max * dt * 1.5:
            return t
        # Velocity that still stops at d when braking at a_max from here on.
        v_ref = math.copysign(min(v_max, math.sqrt(2.0 * a_max * abs(e))), e)
        a = float(np.clip((v_ref - v) / dt, -a_max, a_max))
        v_new = v + a * dt
        x += 0.5 * (v + v_new) * dt
        v, t = v_new, t + dt
    raise AssertionError("did not converge")


@pytest.mark.parametrize(
    "d, v0",
    [(1.0, 0.0), (2.0, 1.5), (4.0, 2.5), (0.5, -1.0), (1.5, -2.0), (0.2, 2.0), (6.0, 1.0)],
)
def test_time_from_an_initial_speed_matches_integrated_kinematics(d, v0):
    v_max, a_max = 3.0, 5.0
    t = trapezoid_time_from_speed(d, v0, v_max, a_max)
    assert t == pytest.approx(_simulate_bang_bang(d, v0, v_max, a_max), abs=1e-3)


def test_time_from_rest_reduces_to_the_rest_to_rest_profile_and_walking_towards_helps():
    for d in (0.3, 1.0, 5.0):
        assert trapezoid_time_from_speed(d, 0.0, 3.0, 5.0) == pytest.approx(trapezoid_time(d, 3.0, 5.0))
        assert trapezoid_time_from_speed(d, 1.0, 3.0, 5.0) < trapezoid_time(d, 3.0, 5.0)
        assert trapezoid_time_from_speed(d, -1.0, 3.0, 5.0) > trapezoid_time(d, 3.0, 5.0)
    # Moving away at 2 m/s, a = 5: brake 0.4 s over 0.4 m, then rest-to-rest over d + 0.4 m.
    assert trapezoid_time_from_speed(1.0, -2.0, 3.0, 5.0) == pytest.approx(0.4 + 2.0 * math.sqrt(1.4 / 5.0))


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 15.0), st.floats(-3.0, 3.0), st.floats(1.0, 7.5), st.floats(0.5, 8.0))
def test_distance_from_speed_inverts_time_from_speed(d, v0, v_max, a_max):
    v0 = min(v0, v_max)
    if v0 > 0.0 and v0 * v0 / (2.0 * a_max) > d:
        return  # overshoot branch: the base passes the target; the inverse gives the farthest stop instead
    t = trapezoid_time_from_speed(d, v0, v_max, a_max)
    assert trapezoid_distance_from_speed(t, v0, v_max, a_max) == pytest.approx(d, rel=1e-9, abs=1e-9)


def test_check_and_reachable_pose_use_the_base_velocity():
    lim = BaseMotionLimits(max_speed_mps=3.0, max_accel_mps2=5.0, command_latency_s=0.06)
    target = np.array([3.0, 0.0])
    rest = check_base_motion(BasePose(0, 0, 0), target, 0.0, 1.4, lim)
    moving = check_base_motion(BasePose(0, 0, 0), target, 0.0, 1.4, lim, v_world_xy=np.array([2.0, 0.0]))
    assert not rest.feasible and moving.feasible
    # The base coasts 2 m/s * 0.06 s through the latency, then the profile starts at 2 m/s.
    assert moving.distance_m == pytest.approx(3.0 - 0.12)
    assert moving.t_required_s == pytest.approx(0.06 + trapezoid_time_from_speed(2.88, 2.0, 3.0, 5.0))
    away = reachable_pose(BasePose(0, 0, 0), target, 0.0, 1.0, lim, v_world_xy=np.array([-1.0, 0.0]))
    x0 = -0.06
    assert away.x_m == pytest.approx(x0 + trapezoid_distance_from_speed(0.94, -1.0, 3.0, 5.0))
    assert away.x_m < reachable_pose(BasePose(0, 0, 0), target, 0.0, 1.0, lim).x_m


LIM = BaseMotionLimits()


def test_pursuit_from_rest_accelerates_after_the_latency_then_cruises():
    # 10 m away, 0.8 s: the base stands through the 0.06 s latency, accelerates at a to v_max (0.6 s at
    # 5 m/s^2 to 3 m/s), then cruises; nowhere near the braking distance.
    p, v = predict_pursuit(np.zeros(2), None, np.array([10.0, 0.0]), 0.8, LIM)
    t_acc = LIM.max_speed_mps / LIM.max_accel_mps2
    t_cruise = 0.8 - LIM.command_latency_s - t_acc
    expected = 0.5 * LIM.max_accel_mps2 * t_acc**2 + LIM.max_speed_mps * t_cruise
    np.testing.assert_allclose(p, [expected, 0.0], atol=1e-9)
    np.testing.assert_allclose(v, [LIM.max_speed_mps, 0.0], atol=1e-9)


def test_pursuit_of_a_target_inside_the_stopping_distance_overshoots_and_comes_back():
    # Running at 2.5 m/s with the target 0.5 m ahead: the base holds its speed through the latency, then
    # brakes at a_max, so it gets v0 * latency + v0^2 / (2 a) = 0.775 m out before it can turn back.
    v0, d = 2.5, 0.5
    t_stop = LIM.command_latency_s + v0 / LIM.max_accel_mps2
    p, v = predict_pursuit(np.zeros(2), np.array([v0, 0.0]), np.array([d, 0.0]), t_stop, LIM)
    excursion = v0 * LIM.command_latency_s + v0**2 / (2 * LIM.max_accel_mps2)
    assert p[0] == pytest.approx(excursion, abs=0.01)
    assert abs(v[0]) < 0.1
    # Given time, it walks back and settles at the target (inside the arrival tolerance).
    p, v = predict_pursuit(np.zeros(2), np.array([v0, 0.0]), np.array([d, 0.0]), 4.0, LIM)
    assert abs(p[0] - d) < 0.05 + 1e-9 and abs(p[1]) < 1e-9 and np.linalg.norm(v) < 0.05


def test_pursuit_across_the_line_drifts_sideways_while_it_turns():
    # Running at 2 m/s along +y with the target on the x axis: the sideways speed is held through the latency
    # and decays no faster than a_max after it (the acceleration budget is shared with speeding up towards
    # the target), so the base drifts at least v0 * latency + v0^2 / (2 a) sideways (the turn is not free).
    v0 = 2.0
    drift = max(
        predict_pursuit(np.zeros(2), np.array([0.0, v0]), np.array([3.0, 0.0]), t, LIM)[0][1]
        for t in np.arange(0.1, 1.5, 0.01)
    )
    assert drift >= v0 * LIM.command_latency_s + v0**2 / (2 * LIM.max_accel_mps2) - 1e-9
    # It does get there in the end.
    p, _ = predict_pursuit(np.zeros(2), np.array([0.0, v0]), np.array([3.0, 0.0]), 5.0, LIM)
    assert np.linalg.norm(p - [3.0, 0.0]) < 0.05 + 1e-9


def test_pursuit_with_no_time_left_is_the_current_state():
    p, v = predict_pursuit(np.array([1.0, 2.0]), np.array([0.5, 0.0]), np.array([3.0, 0.0]), 0.0, LIM)
    np.testing.assert_allclose(p, [1.0, 2.0])
    np.testing.assert_allclose(v, [0.5, 0.0])


def test_base_velocity_estimate_is_the_window_difference_and_forgets_gaps():
    est = BaseVelocityEstimator(window_s=0.05)
    assert est.update(0.0, np.array([0.0, 0.0])) is None  # one sample: unknown
    v = None
    for k in range(1, 11):
        v = est.update(0.01 * k, np.array([1.5 * 0.01 * k, -0.5 * 0.01 * k]))
    np.testing.assert_allclose(v, [1.5, -0.5], atol=1e-9)
    # A gap longer than the window: unknown again, not at rest.
    assert est.update(1.0, np.array([5.0, 5.0])) is None
    # The clock going backwards (a reset) starts over.
    assert est.update(0.5, np.array([0.0, 0.0])) is None
    with pytest.raises(ValueError, match="min_span_s"):
        BaseVelocityEstimator(window_s=0.01, min_span_s=0.02)
