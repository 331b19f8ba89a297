"""Ball flight model (paper eqs. ekf_dynamics, ball_acc): gravity, linear and quadratic drag, bounce.

The same model is used by the EKF, the short-horizon rollout and the simulator, so what the
estimator believes is what the simulated ball does (spin is not modelled; it goes into Q).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from pipeline.frames import GRAVITY_MPS2

STATE_DIM = 6  # [p (3), v (3)] in the world (odom) frame
_EYE3 = np.eye(3)


@dataclass(frozen=True, kw_only=True)
class BallModel:
    """Physical parameters of the ball and of its bounce.

    gravity_mps2: gravitational acceleration g [m/s^2]
    k1_per_s: linear drag coefficient k1 [1/s] (small for a tennis ball)
    k2_per_m: quadratic drag coefficient k2 = rho Cd A / (2 m) [1/m]; 0.0186 nominal
    restitution: vertical coefficient of restitution e of the bounce [-]
    bounce_friction: sliding friction mu of the bounce [-]; v_t+ = v_t- - mu (1 + e) |v_z-|
    grip_ratio: horizontal speed kept by a ball that grips (rolls) [-]; the slide stops there
    radius_m: ball radius [m]
    bounce_height_m: height z_b of the ball centre at which the bounce fires [m] (= radius)
    """

    gravity_mps2: float = GRAVITY_MPS2
    k1_per_s: float = 0.0
    k2_per_m: float = 0.0186
    restitution: float = 0.75
    bounce_friction: float = 0.6
    grip_ratio: float = 0.6
    radius_m: float = 0.0335
    bounce_height_m: float = 0.0335

    def __post_init__(self) -> None:
        if not 0.0 < self.restitution < 1.0:
            raise ValueError(f"restitution must lie in (0, 1), got {self.restitution}")
        if self.k1_per_s < 0 or self.k2_per_m < 0:
            raise ValueError(f"drag coefficients must be >= 0, got k1={self.k1_per_s}, k2={self.k2_per_m}")
        if not 0.0 <= self.grip_ratio <= 1.0:
            raise ValueError(f"grip_ratio must lie in [0, 1], got {self.grip_ratio}")


def ball_acceleration(v_world: np.ndarray, model: BallModel) -> np.ndarray:
    """a(v) = g - k1 v - k2 |v| v [m/s^2]; v_world (3,) [m/s]."""
    v = np.asarray(v_world, dtype=float)
    speed = math.sqrt(float(v @ v))
    a = -(model.k1_per_s + model.k2_per_m * speed) * v
    a[2] -= model.gravity_mps2
    return a


def acceleration_jacobian(v_world: np.ndarray, model: BallModel) -> np.ndarray:
    """d a / d v (3, 3) = -k1 I - k2 (|v| I + v v^T / |v|)."""
    v = np.asarray(v_world, dtype=float)
    speed = math.sqrt(float(v @ v))
    A = -(model.k1_per_s + model.k2_per_m * speed) * np.eye(3)
    if speed > 1e-9:
        A -= model.k2_per_m * np.outer(v, v) / speed
    return A


def step_state(x: np.ndarray, dt_s: float, model: BallModel) -> np.ndarray:
    """One discrete step of the paper's model (no bounce): p += v dt + a dt^2 / 2, v += a dt."""
    p, v = x[:3], x[3:]
    a = ball_acceleration(v, model)
    return np.concatenate([p + v * dt_s + 0.5 * a * dt_s * dt_s, v + a * dt_s])


def step_jacobian(x: np.ndarray, dt_s: float, model: BallModel) -> np.ndarray:
    """F = d step_state / d x (6, 6)."""
    A = acceleration_jacobian(x[3:], model)
    F = np.eye(STATE_DIM)
    F[:3, 3:] = dt_s * np.eye(3) + 0.5 * dt_s * dt_s * A
    F[3:, 3:] += dt_s * A
    return F


def bounce_velocity(v_world: np.ndarray, model: BallModel) -> np.ndarray:
    """Post-bounce velocity (paper eq. bounce): v_z+ = -e v_z-, horizontal slide-or-grip friction."""
    v = np.array(v_world, dtype=float)
    vz = v[2]
    v_t = math.hypot(v[0], v[1])
    if v_t > 1e-9:
        v_t_after = max(v_t - model.bounce_friction * (1.0 + model.restitution) * abs(vz), model.grip_ratio * v_t)
        v[:2] *= v_t_after / v_t
    v[2] = -model.restitution * vz
    return v


def bounce_jacobian(v_world: np.ndarray, model: BallModel) -> np.ndarray:
    """d x+ / d x- (6, 6) of the bounce map (position unchanged)."""
    J = np.eye(STATE_DIM)
    v = np.asarray(v_world, dtype=float)
    vz = v[2]
    v_t = math.hypot(v[0], v[1])
    J[5, 5] = -model.restitution
    if v_t > 1e-9:
        slide = v_t - model.bounce_friction * (1.0 + model.restitution) * abs(vz)
        if slide > model.grip_ratio * v_t:
            # v_xy+ = v_xy (1 - c |vz| / v_t), c = mu (1 + e)
            c = model.bounce_friction * (1.0 + model.restitution)
            u = v[:2] / v_t
            scale = slide / v_t
            J[3:5, 3:5] = scale * np.eye(2) + c * abs(vz) / v_t * np.outer(u, u)
            J[3:5, 5] = -c * math.copysign(1.0, vz) * u
        else:
            J[3:5, 3:5] = model.grip_ratio * np.eye(2)
    return J


def roots_in_interval(c: float, b: float, a: float, h: float) -> list[float]:
    """Real roots of a tau^2 + b tau + c = 0 with tau in (0, h], sorted (numerically stable)."""
    roots: list[float] = []
    if abs(a) < 1e-12:
        if abs(b) > 1e-12:
            roots.append(-c / b)
    else:
        disc = b * b - 4.0 * a * c
        if disc < 0.0:
            return []
        sq = math.sqrt(disc)
        q = -0.5 * (b + math.copysign(sq, b))
        if q != 0.0:
            roots.extend((q / a, c / q))
        else:
            roots.append(-b / (2.0 * a))
    return sorted(r for r in roots if 1e-12 < r <= h + 1e-12)


def time_to_height(z_m: float, vz_mps: float, az_mps2: float, z_target_m: float, dt_s: float) -> float | None:
    """Earliest tau in (0, dt] with z + vz tau + az tau^2 / 2 = z_target (the step's own polynomial).

    Returns None when the step does not reach the target height.
    """
    roots = roots_in_interval(z_m - z_target_m, vz_mps, 0.5 * az_mps2, dt_s)
    return roots[0] if roots else None


def propagate(
    x: np.ndarray, dt_s: float, model: BallModel, with_jacobian: bool = True
) -> tuple[np.ndarray, np.ndarray | None, bool]:
    """Advance the state by dt with the paper's step, firing the bounce at the contact instant.

    When the ball centre reaches bounce_height_m moving down inside the step, the step is split
    at the contact time (root of the step's own quadratic), the bounce map is applied and the
    remainder is integrated. Returns (x_next (6,), F (6, 6) or None, bounced).
    Across a bounce F includes the saltation term for the state-dependent contact time.
    """
    x = np.asarray(x, dtype=float)
    vx, vy, vz = float(x[3]), float(x[4]), float(x[5])
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    drag = model.k1_per_s + model.k2_per_m * speed
    az = -drag * vz - model.gravity_mps2
    tau = None
    if vz < 0.0 or az < 0.0:
        tau = time_to_height(float(x[2]), vz, az, model.bounce_height_m, dt_s)
        if tau is not None and vz + az * tau >= 0.0:
            tau = None  # reaches z_b while moving up: not a bounce
    if tau is None:
        # Fast path (every filter step): the paper's step and its Jacobian in one pass.
        a = np.array([-drag * vx, -drag * vy, az])
        x_next = np.empty(STATE_DIM)
        x_next[:3] = x[:3] + x[3:] * dt_s + 0.5 * dt_s * dt_s * a
        x_next[3:] = x[3:] + a * dt_s
        if not with_jacobian:
            return x_next, None, False
        A = -drag * _EYE3
        if speed > 1e-9:
            A -= (model.k2_per_m / speed) * np.outer(x[3:], x[3:])
        F = np.eye(STATE_DIM)
        F[:3, 3:] = dt_s * _EYE3 + (0.5 * dt_s * dt_s) * A
        F[3:, 3:] += dt_s * A
        return x_next, F, False
    x_contact = step_state(x, tau, model)
    x_contact[2] = model.bounce_height_m
    x_bounced = x_contact.copy()
    x_bounced[3:] = bounce_velocity(x_contact[3:], model)
    rest = dt_s - tau
    x_next = step_state(x_bounced, rest, model) if rest > 1e-12 else x_bounced
    if not with_jacobian:
        return x_next, None, True
    # Saltation matrix: the reset map's Jacobian corrected for the state-dependent contact time
    # (event g(x) = p_z - z_b = 0), so F stays the true first-order sensitivity across a bounce.
    J_reset = bounce_jacobian(x_contact[3:], model)
    f_minus = np.concatenate([x_contact[3:], ball_acceleration(x_contact[3:], model)])
    f_plus = np.concatenate([x_bounced[3:], ball_acceleration(x_bounced[3:], model)])
    salt = J_reset.copy()
    salt[:, 2] += (f_plus - J_reset @ f_minus) / x_contact[5]
    F = step_jacobian(x_bounced, rest, model) @ salt @ step_jacobian(x, tau, model)
    return x_next, F, True


@lru_cache(maxsize=256)
def _process_noise_cached(dt_s: float, accel_psd: float) -> np.ndarray:
    q = accel_psd
    Q = np.zeros((STATE_DIM, STATE_DIM))
    Q[:3, :3] = q * dt_s**3 / 3.0 * _EYE3
    Q[:3, 3:] = Q[3:, :3] = q * dt_s**2 / 2.0 * _EYE3
    Q[3:, 3:] = q * dt_s * _EYE3
    Q.setflags(write=False)
    return Q


def process_noise(dt_s: float, accel_psd: float) -> np.ndarray:
    """Q for white-noise acceleration with spectral density q [m^2/s^3] over dt (6, 6), read-only.

    Q = q [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]]. It stands for what the model leaves out:
    spin (Magnus lift up to ~0.4 g), drag-coefficient spread and wind. Cached: camera frames
    arrive at a handful of distinct dt values.
    """
    return _process_noise_cached(float(dt_s), float(accel_psd))
