"""Tests for pipeline.planning.impact: racket-impact model and return aiming."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from pipeline.court import Court
from pipeline.frames import GRAVITY_MPS2
from pipeline.planning.impact import (
    ImpactConfig,
    ImpactModelError,
    ball_velocity_after_impact,
    plan_return,
    racket_orientation,
    solve_racket,
    solve_return_velocity,
)

CFG = ImpactConfig()
vec = st.lists(st.floats(-20, 20), min_size=3, max_size=3).map(np.array)


def _two_body_normal(v_ball_n: float, v_racket_n: float, m: float, M: float, e: float) -> float:
    """Ball's outgoing normal velocity from momentum conservation and Newton's restitution law."""
    # m v1 + M v2 = m v1' + M v2';  v2' - v1' = -e (v2 - v1)
    A = np.array([[m, M], [-1.0, 1.0]])
    b = np.array([m * v_ball_n + M * v_racket_n, -e * (v_racket_n - v_ball_n)])
    return float(np.linalg.solve(A, b)[0])


def test_apparent_restitution_matches_free_racket_collision():
    r = CFG.ball_mass_kg / CFG.racket_effective_mass_kg
    assert CFG.apparent_restitution == pytest.approx((CFG.strings_restitution - r) / (1 + r))
    # Cross: e_A about 0.4 for a free racket hit off the node, higher towards the throat / with the hand's
    # mass added; the default is calibrated on the simulated racket held by the servoed arm (about 0.55).
    assert 0.35 < CFG.apparent_restitution < 0.6
    for v_ball, v_racket in [(-20.0, 0.0), (-10.0, 8.0), (0.0, 10.0)]:
        expected = _two_body_normal(v_ball, v_racket, CFG.ball_mass_kg, CFG.racket_effective_mass_kg, CFG.strings_restitution)
        n = np.array([1.0, 0.0, 0.0])
        out = ball_velocity_after_impact(np.array([v_ball, 0, 0]), n, np.array([v_racket, 0, 0]), CFG)
        assert out[0] == pytest.approx(expected)


@settings(max_examples=50, deadline=None)
@given(vec, vec, vec)
def test_impact_is_galilean_invariant(v_in, v_r, u):
    n = np.array([0.6, 0.0, 0.8])
    a = ball_velocity_after_impact(v_in, n, v_r, CFG)
    b = ball_velocity_after_impact(v_in + u, n, v_r + u, CFG)
    np.testing.assert_allclose(b, a + u, atol=1e-9)


def test_tangential_velocity_kept_with_factor_on_fixed_racket():
    v_in = np.array([-10.0, 3.0, 0.0])
    out = ball_velocity_after_impact(v_in, np.array([1.0, 0, 0]), np.zeros(3), CFG)
    np.testing.assert_allclose(out, [CFG.apparent_restitution * 10.0, CFG.tangential_retention * 3.0, 0.0])


@settings(max_examples=50, deadline=None)
@given(st.floats(-25, -3), st.floats(-4, 4), st.floats(-6, 6), st.floats(8, 25), st.floats(-4, 4), st.floats(1, 8))
def test_solve_racket_reproduces_requested_outgoing_velocity(vx, vy, vz, ox, oy, oz):
    v_in, v_out = np.array([vx, vy, vz]), np.array([ox, oy, oz])
    sol = solve_racket(v_in, v_out, CFG)
    assert np.linalg.norm(sol.n_world) == pytest.approx(1.0)
    np.testing.assert_allclose(ball_velocity_after_impact(v_in, sol.n_world, sol.v_world_racket, CFG), v_out, atol=1e-9)


def _fly(p0, v0, k2):
    """Independent reference: gravity + quadratic drag with scipy's RK45 and a ground event."""

    def f(_t, s):
        v = s[3:]
        return np.r_[v, -k2 * np.linalg.norm(v) * v - np.array([0, 0, GRAVITY_MPS2])]

    ground = lambda _t, s: s[2]  # noqa: E731
    ground.terminal, ground.direction = True, -1
    return solve_ivp(f, (0, 5), np.r_[p0, v0], events=ground, rtol=1e-9, atol=1e-9, dense_output=True)


@pytest.mark.parametrize(
    "p_hit, v_in, target",
    [
        ((0.3, -0.5, 0.95), (-9.0, 0.5, 2.5), (18.0, 0.0, 0.0)),
        ((0.0, -2.0, 0.95), (-7.0, -1.0, -0.5), (20.0, 2.5, 0.0)),
        ((-0.5, 1.0, 0.80), (-12.0, 0.0, 1.0), (16.0, -2.0, 0.0)),
    ],
)
def test_return_lands_on_target_and_clears_net(p_hit, v_in, target):
    cfg = ImpactConfig(p_world_target=target, max_racket_speed_mps=40.0)
    p_hit, v_in = np.array(p_hit), np.array(v_in)
    sol = plan_return(p_hit, v_in, cfg)
    assert sol.feasible, sol.reason
    v_out = ball_velocity_after_impact(v_in, sol.n_world, sol.v_world_racket, cfg)
    flight = _fly(p_hit, v_out, cfg.drag_k2_per_m)
    landing = flight.y_events[0][0][:3]
    assert np.linalg.norm(landing[:2] - np.array(target[:2])) < 0.25
    # Height when the ball passes the net plane.
    court = Court()
    ts = np.linspace(0, flight.t_events[0][0], 4000)
    xs = flight.sol(ts)
    i = int(np.argmax(xs[0] >= court.net_x_m))
    assert xs[2, i] > court.net_height_at(xs[1, i]) + 0.3


def test_drag_needs_a_faster_shot_than_vacuum():
    p_hit = np.array([0.0, 0.0, 0.95])
    fast = np.linalg.norm(solve_return_velocity(p_hit, ImpactConfig()))
    vacuum = np.linalg.norm(solve_return_velocity(p_hit, ImpactConfig(drag_k2_per_m=0.0)))
    assert fast > vacuum * 1.05


def test_unreachable_target_raises_and_slow_racket_is_flagged():
    with pytest.raises(ImpactModelError, match="beyond the net"):
        solve_return_velocity(np.array([0.0, 0.0, 1.0]), ImpactConfig(p_world_target=(5.0, 0.0, 0.0)))
    sol = plan_return(np.array([0.3, -0.5, 0.95]), np.array([-9.0, 0.5, 2.5]), ImpactConfig(max_racket_speed_mps=3.0))
    assert not sol.feasible and "exceeds max" in sol.reason


def test_racket_orientation_is_a_rotation_with_x_on_the_normal():
    R = racket_orientation(np.array([0.9, 0.1, 0.2]))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 0], np.array([0.9, 0.1, 0.2]) / np.linalg.norm([0.9, 0.1, 0.2]))


def test_swing_along_a_given_direction_reproduces_the_requested_return():
    """A horizontal stroke (racket velocity fixed in direction, not along n): the solved face normal and
    speed give exactly v_out through the impact law, and along the flat solution's own normal the
    speed equals the flat closed form."""
    from pipeline.planning.impact import ImpactConfig, ball_velocity_after_impact, solve_racket, solve_racket_along

    cfg = ImpactConfig(max_racket_speed_mps=20.0)
    v_in, v_out = np.array([-10.0, 0.5, 2.0]), np.array([12.0, 0.3, 6.0])
    d = np.array([0.9, 0.43, 0.0]) / np.linalg.norm([0.9, 0.43, 0.0])
    sol = solve_racket_along(v_in, v_out, d, cfg)
    assert sol.feasible
    np.testing.assert_allclose(sol.v_world_racket / sol.racket_speed_mps, d, atol=1e-12)
    np.testing.assert_allclose(ball_velocity_after_impact(v_in, sol.n_world, sol.v_world_racket, cfg), v_out, atol=1e-6)
    flat = solve_racket(v_in, v_out, cfg)
    along = solve_racket_along(v_in, v_out, flat.n_world, cfg)
    assert along.racket_speed_mps == pytest.approx(flat.racket_speed_mps, abs=1e-6)
    assert sol.racket_speed_mps > flat.racket_speed_mps  # a swing off the normal wastes speed
