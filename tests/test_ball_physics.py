"""MuJoCo ball flight and bounce against the simulator's own ball model (sim.ball), written here from the force laws."""
from __future__ import annotations

import numpy as np
import pytest

from sim.ball import BallFlightParams, damping_ratio_for_restitution, drag_force_world
from sim.scene import SceneConfig
from sim.world import SimWorld


def _acceleration(v: np.ndarray) -> np.ndarray:
    """g + drag -1/2 rho C_D A |v| v / m of a non-spinning ball (rho 1.2, C_D 0.507, r 33.5 mm, m 57 g)."""
    k = 0.5 * 1.2 * 0.507 * np.pi * 0.0335**2 / 0.057
    return -k * np.linalg.norm(v) * v + np.array([0.0, 0.0, -9.80665])


def _rk4_flight(p0: np.ndarray, v0: np.ndarray, t_end_s: float, dt_s: float = 1e-4) -> np.ndarray:
    """Reference solution of p'' = a(v) by classical RK4 on a fine step."""
    x = np.concatenate([p0, v0]).astype(float)

    def f(s: np.ndarray) -> np.ndarray:
        return np.concatenate([s[3:], _acceleration(s[3:])])

    for _ in range(int(round(t_end_s / dt_s))):
        k1 = f(x)
        k2 = f(x + 0.5 * dt_s * k1)
        k3 = f(x + 0.5 * dt_s * k2)
        k4 = f(x + dt_s * k3)
        x = x + dt_s / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


@pytest.fixture(scope="module")
def world() -> SimWorld:
    return SimWorld(SceneConfig())


def test_drag_force_opposes_velocity_with_quadratic_magnitude() -> None:
    f = drag_force_world(np.array([20.0, 0.0, 0.0]), 0.057, BallFlightParams())
    # 1/2 rho C_D A v^2 / m = 0.5 * 1.2 * 0.507 * pi * 0.0335^2 * 400 / 0.057 = 7.53 m/s^2 at 20 m/s
    # (REFERENCE_NUMBERS quotes about 7.4 for the estimator's k2 = 0.0186 1/m).
    assert f[0] < 0 and abs(f[1]) < 1e-12
    np.testing.assert_allclose(-f[0] / 0.057, 7.53, atol=0.01)


def test_damping_ratio_inverts_restitution() -> None:
    for e in (0.3, 0.75, 0.9):
        z = damping_ratio_for_restitution(e)
        np.testing.assert_allclose(np.exp(-np.pi * z / np.sqrt(1 - z * z)), e, rtol=1e-12)


def test_free_flight_matches_the_drag_law_within_1cm_over_1s(world: SimWorld) -> None:
    world.reset()
    p0 = np.array([20.0, 1.0, 2.5])
    v0 = np.array([-18.0, -0.8, 3.0])
    world.set_ball(p0, v0)
    n = int(round(1.0 / world.timestep_s))
    world.step(n)
    p_sim, v_sim = world.ball_state()
    ref = _rk4_flight(p0, v0, 1.0)
    assert not world.contacts, "the ball must fly free (no contact) in this test"
    assert np.linalg.norm(p_sim - ref[:3]) < 0.01
    assert np.linalg.norm(v_sim - ref[3:]) < 0.05
    # And drag really acts: a vacuum flight would be metres away.
    p_vacuum = p0 + v0 * 1.0 + 0.5 * np.array([0, 0, -world.config.ball.model.gravity_mps2])
    assert np.linalg.norm(p_sim - p_vacuum) > 1.0


@pytest.mark.parametrize("vz_in", [-3.0, -7.0, -12.0])
def test_floor_bounce_restitution_matches_configured_e(world: SimWorld, vz_in: float) -> None:
    world.reset()
    e = world.court_surface.restitution
    r = world.config.ball.radius_m
    world.set_ball(np.array([3.0, 0.0, r + 0.003]), np.array([8.0, 0.0, vz_in]))
    touched = False
    for _ in range(200):
        contacts = world.step(1)
        if any(c.geom == world.floor_geom for c in contacts):
            touched = True
        elif touched:
            break
    assert touched
    _, v_out = world.ball_state()
    # Remove the gravity/drag impulse gathered during the few-ms contact by comparing velocities
    # just before and after: measured e within +/-0.03.
    assert abs(-v_out[2] / vz_in - e) < 0.03
    # Friction slows the ball but it keeps moving forward (slide-or-grip: 0.5-0.9 of v_x).
    assert 0.5 * 8.0 < v_out[0] < 0.9 * 8.0


def test_dropped_ball_rebound_height_follows_e_squared(world: SimWorld) -> None:
    world.reset()
    r = world.config.ball.radius_m
    h0 = 2.54  # ITF drop test height [m] (bottom of the ball)
    world.set_ball(np.array([3.0, 2.0, h0 + r]), np.zeros(3))
    z_max_after = 0.0
    bounced = False
    for _ in range(3000):
        contacts = world.step(1)
        p, v = world.ball_state()
        if contacts:
            bounced = True
        if bounced and not contacts:
            z_max_after = max(z_max_after, p[2] - r)
            if v[2] < 0:
                break
    e = world.court_surface.restitution
    # Drag lowers the rebound a little below e^2 h0; expect within a few percent.
    ratio = z_max_after / h0
    assert e**2 * 0.9 < ratio < e**2 * 1.05


def test_ball_passes_through_robot_body_without_contact(world: SimWorld) -> None:
    world.reset()
    # Aim at the pelvis from the front; it must not register any contact with robot geoms.
    world.set_ball(np.array([2.0, 0.0, 0.79]), np.array([-10.0, 0.0, 1.0]))
    contacts = world.step(300)
    robot_like = [c.geom for c in contacts if c.geom not in world.info.racket_geoms and c.geom != world.floor_geom]
    assert robot_like == []
