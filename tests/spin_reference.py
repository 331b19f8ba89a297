"""Independent reference physics of a spinning tennis ball for the estimator's tests and benchmark.

Written apart from pipeline.estimation (and with a different lift model) so that the filter is
checked against physics it did not compute itself:
- flight: gravity, quadratic drag k2 |v| v, Magnus lift with the non-linear lift coefficient
  C_L = 1 / (2 + v / (r w_perp)) (Cross & Lindsey, Sports Eng. 2014; issue #17),
  a_L = rho A C_L |v|^2 / (2 m) along w x v, and an exponential spin decay w' = -w / SPIN_DECAY_S;
- bounce: a rigid-body frictional impact of a thin shell (I = 2/3 m r^2) on the court, with the
  court's restitution e and sliding friction mu: the contact point's slip is opposed by Coulomb
  friction until it vanishes (the ball rolls); angular momentum about the contact point is
  conserved once it rolls (R. Cross, Am. J. Phys. 70, 2002).
Integrated with RK4 at a fine step; the contact instant is interpolated inside the step.
"""
from __future__ import annotations

import math

import numpy as np

G = 9.80665
RHO_A_OVER_2M = 1.21 * math.pi * 0.0335**2 / (2 * 0.057)  # rho A / (2 m) [1/m], ITF ball, sea-level air
RADIUS_M = 0.0335
SHELL_INERTIA = 2.0 / 3.0  # I / (m r^2) of a thin spherical shell
SPIN_DECAY_S = 10.0  # spin e-folding time in flight [s] (an assumption: a few per cent over a rally shot)


def magnus_acceleration(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Lift a_L [m/s^2] of a ball moving at v [m/s] spinning at w [rad/s], along w x v."""
    c = np.cross(w, v)
    nc = float(np.linalg.norm(c))
    speed = float(np.linalg.norm(v))
    if nc < 1e-12 or speed < 1e-9:
        return np.zeros(3)
    w_perp = nc / speed  # |w x v| / |v|
    c_lift = 1.0 / (2.0 + speed / (RADIUS_M * w_perp))
    return RHO_A_OVER_2M * c_lift * speed * speed * c / nc


def derivative(state, k2: float) -> list[float]:
    """d/dt of [p, v, w] (9,), in plain floats (the reference integrates thousands of steps)."""
    _, _, _, vx, vy, vz, wx, wy, wz = (float(c) for c in state)
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    ax, ay, az = -k2 * speed * vx, -k2 * speed * vy, -G - k2 * speed * vz
    cx, cy, cz = wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx  # w x v
    nc = math.sqrt(cx * cx + cy * cy + cz * cz)
    if nc > 1e-12 and speed > 1e-9:
        c_lift = 1.0 / (2.0 + speed * speed / (RADIUS_M * nc))  # v / (r w_perp), w_perp = |w x v| / v
        f = RHO_A_OVER_2M * c_lift * speed * speed / nc
        ax, ay, az = ax + f * cx, ay + f * cy, az + f * cz
    d = -1.0 / SPIN_DECAY_S
    return [vx, vy, vz, ax, ay, az, d * wx, d * wy, d * wz]


def rigid_bounce(state: np.ndarray, e: float, mu: float) -> np.ndarray:
    """Post-impact [p, v, w] of a thin shell hitting the court z = r, with restitution e and friction mu."""
    out = state.copy()
    v, w = state[3:6], state[6:9]
    vz_in = v[2]
    # Contact point (at -r z from the centre) velocity, tangential part.
    slip = v[:2] + np.array([-RADIUS_M * w[1], RADIUS_M * w[0]])
    s = float(np.linalg.norm(slip))
    normal_impulse = (1.0 + e) * abs(vz_in)  # per unit mass
    if s > 1e-12:
        # Impulse to stop the slip: d slip = J (1 + m r^2 / I).
        to_roll = s / (1.0 + 1.0 / SHELL_INERTIA)
        jt = min(mu * normal_impulse, to_roll)
        J = -jt * slip / s
        out[3:5] = v[:2] + J
        # I dw = r_c x (m J), r_c = (0, 0, -r).
        dw = np.cross(np.array([0.0, 0.0, -RADIUS_M]), np.array([J[0], J[1], 0.0])) / (SHELL_INERTIA * RADIUS_M**2)
        out[6:9] = w + dw
    out[5] = -e * vz_in
    return out


def spin_trajectory(
    x0: np.ndarray,
    duration_s: float,
    court: tuple[float, float] = (0.75, 0.6),
    k2: float = 0.0186,
    h: float = 5e-4,
) -> tuple[np.ndarray, np.ndarray]:
    """RK4 of [p, v, w] (9,) from x0 with the court (e, mu); returns times (N,) and states (N, 9)."""
    e, mu = court
    n = int(round(duration_s / h))
    xs = np.empty((n + 1, 9))
    x = [float(c) for c in x0]
    xs[0] = x
    for i in range(n):
        k_1 = derivative(x, k2)
        k_2 = derivative([a + 0.5 * h * b for a, b in zip(x, k_1)], k2)
        k_3 = derivative([a + 0.5 * h * b for a, b in zip(x, k_2)], k2)
        k_4 = derivative([a + h * b for a, b in zip(x, k_3)], k2)
        x_new = [a + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k_1, k_2, k_3, k_4)]
        if x_new[2] < RADIUS_M and x_new[5] < 0:
            frac = (x[2] - RADIUS_M) / (x[2] - x_new[2])
            xc = np.array([a + frac * (b - a) for a, b in zip(x, x_new)])
            xc[2] = RADIUS_M
            xc = rigid_bounce(xc, e, mu)
            x_new = [float(a) + (1 - frac) * h * b for a, b in zip(xc, derivative(xc, k2))]
        x = x_new
        xs[i + 1] = x
    return np.arange(n + 1) * h, xs


def topspin(v: np.ndarray, rev_per_s: float) -> np.ndarray:
    """Spin vector [rad/s] of topspin (rev_per_s > 0) or slice (< 0) for a ball moving at v.

    Topspin turns the ball's top forward: w = -|w| (v_hat_xy x z), so the lift w x v points down.
    """
    d = np.array([v[0], v[1], 0.0])
    d /= np.linalg.norm(d)
    axis = np.cross(d, np.array([0.0, 0.0, 1.0]))  # horizontal, right of the direction of travel
    return -2.0 * math.pi * rev_per_s * axis
