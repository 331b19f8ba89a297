"""Spinning ball: Magnus flight, spin decay and the spin-slip court bounce, checked against physics written here."""
from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sim.ball import BallFlightParams, aero_acceleration, fly_ball, magnus_acceleration, spin_to_omega_world
from sim.court_surface import (COURT_PROFILES, CourtSurface, CourtSurfaceError, court_bounce, court_profile,
                               draw_surface)  # fmt: skip

RHO, CD, MASS, RADIUS = 1.2, 0.507, 0.057, 0.0335  # Cross & Lindsey 2014; ITF ball
AREA = math.pi * RADIUS**2
G = 9.80665
I_SHELL = 2.0 / 3.0 * MASS * RADIUS**2
REV = 2.0 * math.pi


def _lift_coefficient(v: float, omega_perp: float) -> float:
    """Stepanek (1988): C_L = 1 / (2.022 + 0.981 v / (r omega))."""
    return 0.0 if omega_perp == 0.0 else 1.0 / (2.022 + 0.981 * v / (RADIUS * omega_perp))


def _reference_rhs(_t: float, x: np.ndarray) -> np.ndarray:
    """Flight written from the force laws: F_D = -1/2 rho C_D A |v| v, F_L = 1/2 rho C_L A |v|^2 (w x v)/|w x v|."""
    v, w = x[3:6], x[6:9]
    speed = np.linalg.norm(v)
    a = -0.5 * RHO * CD * AREA * speed * v / MASS
    c = np.cross(w, v)
    if np.linalg.norm(c) > 0:
        w_perp = np.linalg.norm(c) / speed
        a = a + 0.5 * RHO * _lift_coefficient(speed, w_perp) * AREA * speed**2 * c / np.linalg.norm(c) / MASS
    a[2] -= G
    return np.concatenate([v, a, -w / 25.0])


def test_magnus_acceleration_along_omega_cross_v_about_a_sixth_of_g_at_30_revs_15_mps() -> None:
    params = BallFlightParams()
    v = np.array([15.0, 0.0, 0.0])
    w = np.array([0.0, -30.0 * REV, 0.0])  # backspin for a ball flying +x: lifts
    a = magnus_acceleration(v, w, params)
    c = np.cross(w, v)
    assert np.dot(a, c) / (np.linalg.norm(a) * np.linalg.norm(c)) > 1 - 1e-12
    expected = 0.5 * RHO * _lift_coefficient(15.0, 30.0 * REV) * AREA * 15.0**2 / MASS
    np.testing.assert_allclose(np.linalg.norm(a), expected, rtol=1e-9)
    assert 1.5 < np.linalg.norm(a) < 2.2  # issue #17: "about 1.7 m/s^2, a sixth of gravity"
    assert a[2] > 0  # backspin floats
    # Topspin about the same axis pulls the ball down; spin along v makes no Magnus force.
    assert magnus_acceleration(v, -w, params)[2] < 0
    np.testing.assert_allclose(magnus_acceleration(v, np.array([50.0, 0, 0]), params), 0.0, atol=1e-12)


def test_drag_is_independent_of_spin_and_quadratic() -> None:
    params = BallFlightParams()
    v = np.array([0.0, 20.0, 0.0])
    a_flat = aero_acceleration(v, np.zeros(3), params)
    np.testing.assert_allclose(a_flat, [0.0, -0.5 * RHO * CD * AREA * 400.0 / MASS, 0.0], rtol=1e-9)
    a_spin = aero_acceleration(v, np.array([0.0, 0.0, 40.0 * REV]), params)
    np.testing.assert_allclose(np.dot(a_spin, v) / 20.0, a_flat[1], rtol=1e-9)  # C_D constant with spin


@pytest.mark.parametrize("topspin_rps, sidespin_rps", [(0.0, 0.0), (40.0, 0.0), (-30.0, 10.0)])
def test_free_flight_with_spin_matches_an_independent_integration(topspin_rps: float, sidespin_rps: float) -> None:
    p0, v0 = np.array([0.0, 0.0, 30.0]), np.array([18.0, -2.0, 5.0])
    w0 = spin_to_omega_world(v0, topspin_rps, sidespin_rps)
    ref = solve_ivp(_reference_rhs, (0.0, 1.2), np.concatenate([p0, v0, w0]), method="DOP853", rtol=1e-11, atol=1e-11)
    traj = fly_ball(p0, v0, w0, 1.2, dt_s=1e-3)
    assert traj.bounces == []
    np.testing.assert_allclose(traj.p_world[-1], ref.y[:3, -1], atol=1e-6)
    np.testing.assert_allclose(traj.v_world[-1], ref.y[3:6, -1], atol=1e-6)
    np.testing.assert_allclose(traj.omega_world_radps[-1], ref.y[6:, -1], atol=1e-6)


def test_topspin_dips_and_backspin_floats_against_a_flat_ball() -> None:
    p0, v0 = np.array([0.0, 0.0, 1.0]), np.array([20.0, 0.0, 3.0])
    landing = {}
    for spin in (-40.0, 0.0, 40.0):
        traj = fly_ball(p0, v0, spin_to_omega_world(v0, spin), 3.0)
        landing[spin] = traj.bounces[0][1][0]
    assert landing[40.0] < landing[0.0] - 1.0 and landing[-40.0] > landing[0.0] + 1.0


def _bounce(v, w, surface=CourtSurface(restitution=0.77, sliding_friction=0.6)):
    return court_bounce(np.asarray(v, float), np.asarray(w, float), surface, mass_kg=MASS, radius_m=RADIUS,
                        inertia_kgm2=I_SHELL)  # fmt: skip


def test_topspin_bounce_keeps_more_horizontal_speed_than_flat_and_slice_less() -> None:
    v_in = np.array([-15.0, 0.0, -6.0])  # ball flying towards -x
    vx = {}
    for spin in (-40.0, 0.0, 40.0):
        vx[spin] = -_bounce(v_in, spin_to_omega_world(v_in, spin)).v_world[0]
    assert vx[40.0] > vx[0.0] > vx[-40.0] > 0.0


def test_gripping_bounce_conserves_angular_momentum_about_the_contact_point_and_leaves_rolling() -> None:
    v_in = np.array([6.0, 1.0, -8.0])  # steep: friction stops the slip
    w_in = np.array([10.0, -30.0, 5.0])
    out = _bounce(v_in, w_in)
    assert out.gripped

    def l_contact(v, w):  # L about the contact point: I w + m (r z) x v
        return I_SHELL * w + MASS * np.cross([0.0, 0.0, RADIUS], v)

    np.testing.assert_allclose(l_contact(out.v_world, out.omega_world_radps), l_contact(v_in, w_in), atol=1e-12)
    # Rolling at the end (Brody): the lowest point is at rest, v_t = r (w x z)...
    u = out.v_world[:2] + RADIUS * np.array([-out.omega_world_radps[1], out.omega_world_radps[0]])
    np.testing.assert_allclose(u, 0.0, atol=1e-12)
    # ...and the flat-ball horizontal speed left is 1 / (1 + I / (m r^2)) = 3/5 for a thin shell.
    flat = _bounce(np.array([6.0, 0.0, -8.0]), np.zeros(3))
    np.testing.assert_allclose(flat.v_world[0], 6.0 * 3.0 / 5.0, rtol=1e-12)
    np.testing.assert_allclose(out.v_world[2], 0.77 * 8.0, rtol=1e-12)


def test_sliding_bounce_friction_impulse_is_mu_times_normal_impulse() -> None:
    surface = CourtSurface(restitution=0.75, sliding_friction=0.5)
    v_in = np.array([20.0, -5.0, -3.0])  # shallow and fast: slides throughout
    out = _bounce(v_in, np.zeros(3), surface)
    assert not out.gripped
    dv = out.v_world - v_in
    np.testing.assert_allclose(MASS * dv[2], MASS * 1.75 * 3.0, rtol=1e-12)
    np.testing.assert_allclose(MASS * np.linalg.norm(dv[:2]), 0.5 * MASS * dv[2], rtol=1e-12)
    # The friction opposes the sliding direction, and the spin it gives is topspin about z x v_t.
    np.testing.assert_allclose(dv[:2] / np.linalg.norm(dv[:2]), -v_in[:2] / np.linalg.norm(v_in[:2]), atol=1e-12)
    assert np.dot(out.omega_world_radps, np.cross([0, 0, 1.0], v_in)) > 0
    # Angular momentum about the contact point holds in a sliding impact too (both impulses act there).
    np.testing.assert_allclose(I_SHELL * out.omega_world_radps + MASS * np.cross([0, 0, RADIUS], out.v_world),
                               MASS * np.cross([0, 0, RADIUS], v_in), atol=1e-12)  # fmt: skip


def test_bounce_rejects_a_rising_ball_and_bad_surfaces() -> None:
    with pytest.raises(CourtSurfaceError, match="moving down"):
        _bounce([1.0, 0.0, 2.0], np.zeros(3))
    with pytest.raises(CourtSurfaceError, match="restitution"):
        CourtSurface(restitution=1.2, sliding_friction=0.5)
    with pytest.raises(CourtSurfaceError, match="clay"):
        court_profile("carpet")


def test_court_profiles_stay_in_itf_bands_and_order_by_pace() -> None:
    for profile in COURT_PROFILES.values():
        assert 0.73 <= profile.restitution[0] <= profile.restitution[1] <= 0.81
        assert 0.4 <= profile.sliding_friction[0] <= profile.sliding_friction[1] <= 0.9

    def cpr(s):  # ITF court pace rating
        return 100.0 * (1.0 - s.sliding_friction) + 150.0 * (0.81 - s.restitution)

    assert cpr(court_profile("clay").nominal) < cpr(court_profile("hard").nominal) < cpr(court_profile("grass").nominal)


def test_surface_draws_are_deterministic_per_seed_and_index_and_fill_the_ranges() -> None:
    hard = COURT_PROFILES["hard"]
    a = [draw_surface(hard, 4, i) for i in range(200)]
    b = [draw_surface("hard", 4, i) for i in reversed(range(200))][::-1]
    assert a == b  # order of drawing does not matter
    assert draw_surface(hard, 5, 0) != a[0]
    e = np.array([s.restitution for s in a])
    mu = np.array([s.sliding_friction for s in a])
    assert hard.restitution[0] <= e.min() and e.max() <= hard.restitution[1]
    assert hard.sliding_friction[0] <= mu.min() and mu.max() <= hard.sliding_friction[1]
    assert np.ptp(e) > 0.8 * np.diff(hard.restitution)[0] and np.ptp(mu) > 0.8 * np.diff(hard.sliding_friction)[0]


def test_world_ball_spins_decays_and_bounces_with_the_launch_surface() -> None:
    from sim.scene import SceneConfig
    from sim.world import SimWorld

    world = SimWorld(SceneConfig())
    r = world.config.ball.radius_m
    v_in = np.array([-12.0, 0.0, -5.0])
    results = {}
    for spin in (-40.0, 0.0, 40.0):
        world.reset()
        world.set_court_surface(CourtSurface(restitution=0.78, sliding_friction=0.6))
        w0 = spin_to_omega_world(v_in, spin)
        world.set_ball(np.array([3.0, 0.0, r + 0.004]), v_in, w0)
        for _ in range(30):
            if any(c.geom == world.floor_geom for c in world.step(1)):
                break
        else:
            pytest.fail("no floor contact")
        _, v_out = world.ball_state()
        results[spin] = -v_out[0]
        assert abs(-v_out[2] / v_in[2] - 0.78) < 0.03
    assert results[40.0] > results[0.0] > results[-40.0]
    # Spin in the world frame survives the ball's own rotation, and decays with tau = 25 s.
    world.reset()
    w0 = np.array([0.0, 50.0 * REV, 30.0 * REV])
    world.set_ball(np.array([5.0, 0.0, 30.0]), np.array([0.0, 0.0, 5.0]), w0)
    world.step(int(round(0.5 / world.timestep_s)))
    np.testing.assert_allclose(world.ball_spin(), w0 * math.exp(-0.5 / 25.0), rtol=2e-3, atol=1e-6)


def test_pipeline_never_imports_the_simulator() -> None:
    """The estimator is never handed the drawn spin or court: nothing in pipeline/ imports sim."""
    root = Path(__file__).resolve().parents[1] / "pipeline"
    offenders = []
    for path in root.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) else [])  # fmt: skip
            offenders += [f"{path.name}: {n}" for n in names if n == "sim" or n.startswith("sim.")]
    assert offenders == []
    from sim.evaluation import PipelineInput

    assert set(PipelineInput.__dataclass_fields__) == {"t_s", "measurement", "T_world_pelvis", "q_joints"}
