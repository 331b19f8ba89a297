"""Ball-racket impact model and return aiming: racket face normal and racket velocity for a return target.

Impact model (world frame, unit string normal n pointing from the strings towards the
outgoing ball, racket velocity V_r just before contact, ball velocity v_in / v_out):

    normal:      v_out.n = -e_A (v_in.n) + (1 + e_A) (V_r.n)
    tangential:  v_out_t = k_t v_in_t + (1 - k_t) V_r_t

e_A is the *apparent* coefficient of restitution of the ball-racket system (Cross,
"The coefficient of restitution for collisions of happy balls, unhappy balls, and tennis
balls", AJP 2000): a free racket recoils, so with the strings' own normal restitution
e_r (about 0.85) and the ratio r = m_ball / M_eff of the ball mass to the racket's
effective mass at the impact point, e_A = (e_r - r) / (1 + r), about 0.4 for a hit away
from the node. k_t is the fraction of the ball's tangential velocity relative to the
strings that survives the impact: a thin spherical shell (I = 2/3 m R^2) that ends the
impact rolling keeps 3/5 of it. Both relations are Galilean invariant (they hold in the
racket's frame).

Solving for a flat swing (V_r = V n, no tangential racket velocity) gives the closed form

    v_out - k_t v_in = n [(1 + e_A) V - (e_A + k_t) (v_in.n)]
    => n = w / |w| with w = v_out - k_t v_in,  V = (|w| + (e_A + k_t) (v_in.n)) / (1 + e_A)

so the swing direction d_swing equals n. For a swing whose direction d is given by the stroke
(a torso rotation moves the racket horizontally), the same relations give

    v_out - k_t v_in - (1 - k_t) V d = (e_A + k_t) ((V d - v_in).n) n

so n = w' / |w'| with w' the left side, and V is the root of the scalar equation
(e_A + k_t) (V d - v_in).n = |w'|, found by bisection (solve_racket_along). The outgoing velocity itself is aimed with a
drag-free two-point ballistic solution (over the net with a clearance, down on the
target) whose speed is then corrected for quadratic air drag by a secant search on a
short integration, keeping the elevation.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from pipeline.court import Court
from pipeline.frames import GRAVITY_MPS2


class ImpactModelError(ValueError):
    """Raised when an impact or aiming problem has no physical solution (e.g. the target is behind the ball)."""


@dataclass(frozen=True, kw_only=True)
class ImpactConfig:
    """Racket-impact and return-aiming parameters.

    strings_restitution: normal restitution e_r of ball on strings, racket clamped [-]
    ball_mass_kg: ball mass [kg]
    racket_effective_mass_kg: racket effective mass at the impact point M_eff [kg]; 0.295 kg (e_A = 0.55)
        matches the apparent restitution measured on the simulated racket held by the servoed arm (median
        0.553, IQR 0.52-0.61, over 67 returned balls of benchmarks/closed_loop_diagnostics.py)
    tangential_retention: k_t, kept fraction of the relative tangential velocity [-]; 0.73 is the median
        measured on the same impacts (a rolling thin shell would keep 0.6)
    p_world_target: return target on the opponent's court, world frame (3,) [m]
    net_clearance_m: height above the net tape at which the return should cross the net [m]
    drag_k2_per_m: quadratic drag coefficient of the returned ball k2 = rho Cd A / (2 m) [1/m]
    max_racket_speed_mps: fastest racket (contact point) speed the swing can produce [m/s]; 7 m/s is what
        the G1's torque-limited arm (25 N m shoulder/elbow, 5 N m wrist) reaches with the 0.3 kg racket in
        the simulator (benchmarks/closed_loop_diagnostics.py)
    drag_iterations: secant iterations that correct the outgoing speed for drag [-]
    flight_dt_s: integration step of the return flight [s]
    aim_options: alternative (target x [m], net clearance [m]) pairs that plan_return_slowest tries
        besides (p_world_target, net_clearance_m); it keeps the one needing the slowest racket
    """

    strings_restitution: float = 0.85
    ball_mass_kg: float = 0.057
    racket_effective_mass_kg: float = 0.295
    tangential_retention: float = 0.73
    p_world_target: tuple[float, float, float] = (18.0, 0.0, 0.0)
    net_clearance_m: float = 0.6
    drag_k2_per_m: float = 0.0186
    max_racket_speed_mps: float = 7.0
    drag_iterations: int = 3
    flight_dt_s: float = 0.01
    aim_options: tuple[tuple[float, float], ...] = ((16.0, 1.0), (16.0, 2.0), (18.0, 1.5))

    def __post_init__(self) -> None:
        if not 0.0 < self.strings_restitution <= 1.0:
            raise ValueError(f"ImpactConfig.strings_restitution must be in (0, 1], got {self.strings_restitution!r}")
        if self.ball_mass_kg <= 0.0 or self.racket_effective_mass_kg <= 0.0:
            raise ValueError("ImpactConfig masses must be > 0")
        if not 0.0 <= self.tangential_retention <= 1.0:
            raise ValueError(f"ImpactConfig.tangential_retention must be in [0, 1], got {self.tangential_retention!r}")
        if self.apparent_restitution <= 0.0:
            raise ValueError(
                f"apparent restitution e_A = {self.apparent_restitution:.3f} <= 0: the racket effective mass "
                f"{self.racket_effective_mass_kg} kg is too small for strings_restitution {self.strings_restitution}"
            )

    @property
    def apparent_restitution(self) -> float:
        """e_A = (e_r - r) / (1 + r) with r = m_ball / M_eff [-]."""
        r = self.ball_mass_kg / self.racket_effective_mass_kg
        return (self.strings_restitution - r) / (1.0 + r)


class RacketSolution(NamedTuple):
    """Racket state at contact that sends the ball out with the requested velocity.

    n_world: unit string normal (3,); v_world_racket: racket velocity V n (3,) [m/s]
    racket_speed_mps: V [m/s]; v_world_out: the outgoing ball velocity it produces (3,) [m/s]
    feasible: V within (0, max_racket_speed] and the ball approaches the strings
    reason: empty when feasible, otherwise why not
    """

    n_world: np.ndarray
    v_world_racket: np.ndarray
    racket_speed_mps: float
    v_world_out: np.ndarray
    feasible: bool
    reason: str


def ball_velocity_after_impact(
    v_world_in: np.ndarray, n_world: np.ndarray, v_world_racket: np.ndarray, config: ImpactConfig
) -> np.ndarray:
    """Outgoing ball velocity (3,) [m/s] for incoming ball velocity, string normal and racket velocity."""
    n = np.asarray(n_world, dtype=float)
    n = n / np.linalg.norm(n)
    v_in = np.asarray(v_world_in, dtype=float)
    v_r = np.asarray(v_world_racket, dtype=float)
    e_a, k_t = config.apparent_restitution, config.tangential_retention
    vin_n, vr_n = float(v_in @ n), float(v_r @ n)
    v_in_t, v_r_t = v_in - vin_n * n, v_r - vr_n * n
    v_out_n = -e_a * vin_n + (1.0 + e_a) * vr_n
    return v_out_n * n + k_t * v_in_t + (1.0 - k_t) * v_r_t


def solve_racket(v_world_in: np.ndarray, v_world_out: np.ndarray, config: ImpactConfig) -> RacketSolution:
    """Closed-form string normal and flat-swing racket velocity turning v_world_in into v_world_out."""
    v_in = np.asarray(v_world_in, dtype=float)
    v_out = np.asarray(v_world_out, dtype=float)
    e_a, k_t = config.apparent_restitution, config.tangential_retention
    w = v_out - k_t * v_in
    w_norm = float(np.linalg.norm(w))
    if w_norm < 1e-9:
        raise ImpactModelError("v_out equals k_t * v_in: the string normal is undefined")
    n = w / w_norm
    vin_n = float(v_in @ n)
    speed = (w_norm + (e_a + k_t) * vin_n) / (1.0 + e_a)
    reason = ""
    if vin_n - speed >= 0.0:
        reason = f"ball does not approach the strings (relative normal speed {vin_n - speed:.2f} m/s >= 0)"
    elif speed <= 0.0:
        reason = f"needs a racket moving backwards ({speed:.2f} m/s)"
    elif speed > config.max_racket_speed_mps:
        reason = f"racket speed {speed:.2f} m/s exceeds max {config.max_racket_speed_mps:.2f} m/s"
    return RacketSolution(n, speed * n, float(speed), v_out.copy(), reason == "", reason)


def solve_racket_along(
    v_world_in: np.ndarray, v_world_out: np.ndarray, d_world_swing: np.ndarray, config: ImpactConfig,
    max_speed_search_mps: float = 40.0,
) -> RacketSolution:
    """String normal and racket speed V for a racket moving along the unit direction d (V_r = V d)."""
    v_in = np.asarray(v_world_in, dtype=float)
    v_out = np.asarray(v_world_out, dtype=float)
    d = np.asarray(d_world_swing, dtype=float)
    d = d / np.linalg.norm(d)
    e_a, k_t = config.apparent_restitution, config.tangential_retention
    base = v_out - k_t * v_in

    def residual(speed: float) -> tuple[float, np.ndarray]:
        w = base - (1.0 - k_t) * speed * d
        w_norm = float(np.linalg.norm(w))
        if w_norm < 1e-9:
            raise ImpactModelError("degenerate swing: the string normal is undefined")
        n = w / w_norm
        return (e_a + k_t) * float((speed * d - v_in) @ n) - w_norm, n

    # The residual is not monotone (for a fast racket w' turns against d): take the first sign change
    # from a racket too slow to one fast enough on a 0.25 m/s grid, then bisect.
    r_prev, n = residual(0.0)
    if r_prev > 0.0:
        return RacketSolution(n, np.zeros(3), 0.0, v_out.copy(), False, "needs a racket moving backwards along the swing")
    lo = hi = None
    for speed in np.arange(0.25, max_speed_search_mps + 1e-9, 0.25):
        r, _ = residual(float(speed))
        if r >= 0.0:
            lo, hi = float(speed) - 0.25, float(speed)
            break
    if lo is None:
        return RacketSolution(n, np.zeros(3), math.inf, v_out.copy(), False,
                              f"no racket speed below {max_speed_search_mps:.0f} m/s along the swing")  # fmt: skip
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        r_mid, _ = residual(mid)
        if r_mid < 0.0:
            lo = mid
        else:
            hi = mid
    speed = 0.5 * (lo + hi)
    _, n = residual(speed)
    reason = ""
    if float((v_in - speed * d) @ n) >= 0.0:
        reason = "ball does not approach the strings"
    elif speed > config.max_racket_speed_mps:
        reason = f"racket speed {speed:.2f} m/s exceeds max {config.max_racket_speed_mps:.2f} m/s"
    return RacketSolution(n, speed * d, float(speed), v_out.copy(), reason == "", reason)


def simulate_flight_to_ground(
    p_world: np.ndarray, v_world: np.ndarray, k2_per_m: float, dt_s: float = 0.005, t_max_s: float = 5.0
) -> tuple[np.ndarray, float]:
    """Integrate gravity + quadratic drag (RK2 midpoint) until z = 0; returns (landing point (3,), flight time [s])."""
    p = np.asarray(p_world, dtype=float).tolist()
    v = np.asarray(v_world, dtype=float).tolist()
    g = GRAVITY_MPS2
    t = 0.0
    while t < t_max_s:
        x, y, z = p
        vx, vy, vz = v
        s = math.sqrt(vx * vx + vy * vy + vz * vz)
        ax, ay, az = -k2_per_m * s * vx, -k2_per_m * s * vy, -g - k2_per_m * s * vz
        mvx, mvy, mvz = vx + 0.5 * dt_s * ax, vy + 0.5 * dt_s * ay, vz + 0.5 * dt_s * az
        ms = math.sqrt(mvx * mvx + mvy * mvy + mvz * mvz)
        v = [vx + dt_s * (-k2_per_m * ms * mvx), vy + dt_s * (-k2_per_m * ms * mvy), vz + dt_s * (-g - k2_per_m * ms * mvz)]
        p = [x + dt_s * mvx, y + dt_s * mvy, z + dt_s * mvz]
        t += dt_s
        if p[2] <= 0.0:
            frac = z / (z - p[2]) if z > p[2] else 1.0
            landing = [x + frac * (p[0] - x), y + frac * (p[1] - y), 0.0]
            return np.array(landing), t - dt_s + frac * dt_s
    raise ImpactModelError(f"ball did not land within {t_max_s} s")


def _two_point_launch(x1: float, z1: float, x2: float, z2: float) -> tuple[float, float]:
    """Drag-free launch (speed [m/s], elevation [rad]) passing through (x1, z1) and (x2, z2) relative to the launch."""
    # z = x tan(theta) - A x^2: linear in (tan(theta), A).
    det = x1 * x2 * x2 - x2 * x1 * x1
    if abs(det) < 1e-9:
        raise ImpactModelError("degenerate aiming points")
    tan_theta = (z1 * x2 * x2 - z2 * x1 * x1) / det
    a = (z1 * x2 - z2 * x1) / det
    if a <= 0.0:
        raise ImpactModelError("aiming points need a trajectory curving upwards")
    theta = math.atan(tan_theta)
    speed = math.sqrt(GRAVITY_MPS2 / (2.0 * a)) / math.cos(theta)
    return speed, theta


def solve_return_velocity(p_world_hit: np.ndarray, config: ImpactConfig, court: Court = Court()) -> np.ndarray:
    """Outgoing ball velocity (3,) [m/s] from p_world_hit that clears the net by ``net_clearance_m``
    and lands (with drag) on ``config.p_world_target``."""
    p0 = np.asarray(p_world_hit, dtype=float)
    target = np.asarray(config.p_world_target, dtype=float)
    d = target[:2] - p0[:2]
    range_m = float(np.hypot(d[0], d[1]))
    if d[0] <= 0.0 or target[0] <= court.net_x_m:
        raise ImpactModelError(f"return target {target.tolist()} must lie beyond the net and ahead of the ball")
    u_xy = d / range_m
    # Horizontal distance to the net plane along the shot direction.
    s_net = (court.net_x_m - p0[0]) / u_xy[0]
    y_net = p0[1] + s_net * u_xy[1]
    z_net = court.net_height_at(y_net) + config.net_clearance_m - p0[2]
    speed, theta = _two_point_launch(s_net, z_net, range_m, target[2] - p0[2])

    def launch(v: float) -> np.ndarray:
        return np.array([v * math.cos(theta) * u_xy[0], v * math.cos(theta) * u_xy[1], v * math.sin(theta)])

    def range_error(v: float) -> float:
        landing, _ = simulate_flight_to_ground(p0, launch(v), config.drag_k2_per_m, config.flight_dt_s)
        return float((landing[:2] - p0[:2]) @ u_xy) - range_m

    if config.drag_k2_per_m > 0.0 and config.drag_iterations > 0:
        v_a, e_a = speed, range_error(speed)
        v_b = speed * 1.15
        for _ in range(config.drag_iterations):
            e_b = range_error(v_b)
            if abs(e_b - e_a) < 1e-9:
                break
            v_a, v_b, e_a = v_b, v_b - e_b * (v_b - v_a) / (e_b - e_a), e_b
            v_b = max(v_b, 0.5 * speed)
        speed = v_b
    return launch(speed)


def racket_orientation(n_world: np.ndarray, up_hint_world: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """Racket frame R_world_racket (3, 3): x = string normal n, z = the up hint made orthogonal to n, y = z x x."""
    x = np.asarray(n_world, dtype=float)
    x = x / np.linalg.norm(x)
    z = np.asarray(up_hint_world, dtype=float) - (np.asarray(up_hint_world, dtype=float) @ x) * x
    if np.linalg.norm(z) < 1e-6:
        z = np.array([1.0, 0.0, 0.0]) - x[0] * x
    z = z / np.linalg.norm(z)
    return np.column_stack([x, np.cross(z, x), z])


def plan_return(
    p_world_hit: np.ndarray, v_world_in: np.ndarray, config: ImpactConfig, court: Court = Court(),
    d_world_swing: np.ndarray | None = None,
) -> RacketSolution:
    """Aim the return: outgoing velocity for the target, then the racket normal and speed that produce it
    (a flat swing, or a swing along ``d_world_swing`` when given)."""
    v_out = solve_return_velocity(p_world_hit, config, court)
    if d_world_swing is None:
        return solve_racket(v_world_in, v_out, config)
    return solve_racket_along(v_world_in, v_out, d_world_swing, config)


def plan_return_slowest(
    p_world_hit: np.ndarray, v_world_in: np.ndarray, config: ImpactConfig, court: Court = Court(),
    d_world_swing: np.ndarray | None = None,
) -> RacketSolution:
    """plan_return over the nominal aim and every ``config.aim_options`` (target depth, net clearance):
    the feasible solution with the slowest racket, else the slowest of all (flagged infeasible).

    A torque-limited arm reaches only moderate racket speeds; a deeper arc (a higher net crossing,
    a target nearer the service line) lets the ball's own rebound do more of the work."""
    options = [(config.p_world_target, config.net_clearance_m)]
    options += [((float(x), config.p_world_target[1], config.p_world_target[2]), float(c)) for x, c in config.aim_options]
    best: RacketSolution | None = None
    for target, clearance in options:
        cfg = dataclasses.replace(config, p_world_target=tuple(target), net_clearance_m=clearance)
        try:
            sol = plan_return(p_world_hit, v_world_in, cfg, court, d_world_swing)
        except ImpactModelError:
            continue
        if best is None or (sol.feasible, -sol.racket_speed_mps) > (best.feasible, -best.racket_speed_mps):
            best = sol
    if best is None:
        raise ImpactModelError(f"no return aim reaches the opponent's court from {np.round(p_world_hit, 2).tolist()}")
    return best
