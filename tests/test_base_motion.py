"""Tests for pipeline.planning.base_motion: trapezoidal time-optimal base feasibility."""
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.planning.base_motion import (
    BaseMotionLimits,
    BasePose,
    check_base_motion,
    reachable_pose,
    required_peak_speed,
    trapezoid_distance,
    trapezoid_time,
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
