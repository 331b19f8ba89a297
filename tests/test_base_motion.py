"""Tests for pipeline.planning.base_motion: trapezoidal time-optimal base feasibility."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.planning.base_motion import (
    BaseMotionLimits,
    BasePose,
    check_base_motion,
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
