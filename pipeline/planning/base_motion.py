"""Time-optimal feasibility of moving the robot base (translation and yaw) into a target pose.

The base is modelled as an omnidirectional planar body whose translation and yaw are
driven independently and simultaneously, each by a time-optimal trapezoidal
(bang-coast-bang) profile under a speed and an acceleration limit that ends at rest on
the target. The time to reach a pose is the command latency plus the slower of the two
profiles. The translation profile may start from the base's current velocity: its
component along the line to the target is the profile's initial speed (a base already
walking towards the target arrives sooner, one walking away first brakes); the component
across the line is ignored, which is optimistic by at most the sideways drift while it
decays. Without a velocity the base is assumed at rest. The limits are set well below
SONIC's RUN mode (7.5 m/s).

When the limits carry an executor model (``BaseMotionLimits.executor``, executor_model.py: a dead time,
a velocity lag, an anisotropic acceleration envelope, speed bands), predict_pursuit integrates that model
instead of the latency-and-acceleration one, and the limits' own fields are the model's conservative
summary (its cap, its smallest acceleration, dead time plus lag as the latency).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from pipeline.frames import wrap_angle, yaw_of_matrix
from pipeline.planning.executor_model import ExecutorModel, accel_bound


@dataclass(frozen=True, kw_only=True)
class BaseMotionLimits:
    """Limits of the base motion used for feasibility and for saturating u_nav.

    max_speed_mps: planar speed limit [m/s] (SONIC WALK tops at 2.5, RUN at 7.5; 3 is a short sprint)
    max_accel_mps2: planar acceleration / deceleration limit [m/s^2]; 5 is what the whole-body
        executor (sim/executor.py, SONIC's stand-in) realises, within a humanoid's sprint start (3-5 m/s^2)
    max_yaw_rate_radps: yaw-rate limit [rad/s]
    max_yaw_accel_radps2: yaw acceleration limit [rad/s^2]
    command_latency_s: delay before a new navigation command moves the base [s]; 0.06 = the executor's
        0.04 s message latency + one 100 Hz command period + margin
    executor: the executor model these limits summarise (ExecutorModel.base_limits), or None: the base is
        what the fields above say (the ideal stand-in)
    """

    max_speed_mps: float = 3.0
    max_accel_mps2: float = 5.0
    max_yaw_rate_radps: float = 2.0
    max_yaw_accel_radps2: float = 6.0
    command_latency_s: float = 0.06
    executor: ExecutorModel | None = None

    def __post_init__(self) -> None:
        for name in ("max_speed_mps", "max_accel_mps2", "max_yaw_rate_radps", "max_yaw_accel_radps2"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"BaseMotionLimits.{name} must be > 0, got {getattr(self, name)!r}")
        if self.command_latency_s < 0.0:
            raise ValueError(f"BaseMotionLimits.command_latency_s must be >= 0, got {self.command_latency_s!r}")


class BasePose(NamedTuple):
    """Planar base (pelvis) pose in the world frame: position (x, y) [m] and heading [rad]."""

    x_m: float
    y_m: float
    yaw_rad: float

    @property
    def p_world_xy(self) -> np.ndarray:
        """Planar position (2,) [m]."""
        return np.array([self.x_m, self.y_m])

    @classmethod
    def from_transform(cls, T_world_pelvis: np.ndarray) -> "BasePose":
        """Planar pose of a pelvis transform (4, 4): its xy translation and heading."""
        T = np.asarray(T_world_pelvis, dtype=float)
        return cls(float(T[0, 3]), float(T[1, 3]), yaw_of_matrix(T[:3, :3]))


class BaseMotionCheck(NamedTuple):
    """Outcome of a feasibility check of a base move.

    distance_m: planar distance to the target [m]; yaw_error_rad: |wrapped yaw change| [rad]
    t_translate_s / t_rotate_s: rest-to-rest profile durations [s]
    t_required_s: latency + max(t_translate_s, t_rotate_s) [s]; t_available_s: time left [s]
    feasible: t_required_s <= t_available_s
    required_peak_speed_mps: smallest peak speed of a trapezoid (at max accel) that covers the
        distance in the time left after the latency [m/s]; inf when no such profile exists
    reachable_distance_m: distance a full-limits profile covers in the time left [m]
    """

    distance_m: float
    yaw_error_rad: float
    t_translate_s: float
    t_rotate_s: float
    t_required_s: float
    t_available_s: float
    feasible: bool
    required_peak_speed_mps: float
    reachable_distance_m: float


def trapezoid_time(distance: float, v_max: float, a_max: float) -> float:
    """Minimum time [s] to cover ``distance`` from rest to rest with |v| <= v_max, |a| <= a_max.

    Triangular profile when the distance is too short to reach v_max (d < v_max^2 / a_max),
    trapezoidal otherwise.
    """
    d = abs(float(distance))
    if d < v_max * v_max / a_max:
        return 2.0 * math.sqrt(d / a_max)
    return d / v_max + v_max / a_max


def trapezoid_distance(t_s: float, v_max: float, a_max: float) -> float:
    """Largest distance [m] a rest-to-rest profile can cover in ``t_s`` seconds (inverse of trapezoid_time)."""
    t = max(float(t_s), 0.0)
    if t < 2.0 * v_max / a_max:
        return a_max * t * t / 4.0
    return v_max * (t - v_max / a_max)


def trapezoid_time_from_speed(distance: float, v0: float, v_max: float, a_max: float) -> float:
    """Minimum time [s] to cover ``distance`` >= 0 along a line starting at speed ``v0`` [m/s] along it
    (negative: moving away) and ending at rest, with |v| <= v_max and |a| <= a_max.

    Moving away: brake to rest (|v0| / a), then rest-to-rest over the distance plus the braking run-out.
    Moving towards with a stopping distance v0^2 / (2 a) beyond the target: brake, then come back.
    Otherwise accelerate from v0 to a peak vp = sqrt(a d + v0^2 / 2) (capped at v_max, then coast) and brake.
    """
    d = abs(float(distance))
    u = min(float(v0), v_max)
    if u <= 0.0:
        return -u / a_max + trapezoid_time(d + u * u / (2.0 * a_max), v_max, a_max)
    s_stop = u * u / (2.0 * a_max)
    if s_stop >= d:
        return u / a_max + trapezoid_time(s_stop - d, v_max, a_max)
    vp = math.sqrt(a_max * d + 0.5 * u * u)
    if vp <= v_max:
        return (vp - u) / a_max + vp / a_max
    d_ramps = (v_max * v_max - u * u) / (2.0 * a_max) + v_max * v_max / (2.0 * a_max)
    return (v_max - u) / a_max + v_max / a_max + (d - d_ramps) / v_max


def trapezoid_distance_from_speed(t_s: float, v0: float, v_max: float, a_max: float) -> float:
    """Largest distance [m] along a line a profile starting at speed ``v0`` and ending at rest covers in
    ``t_s`` seconds (inverse of trapezoid_time_from_speed on its increasing branch); when ``t_s`` is too
    short to stop, the distance of braking all the way."""
    t = max(float(t_s), 0.0)
    u = min(float(v0), v_max)
    if u < 0.0:
        t_brake = -u / a_max
        if t <= t_brake:
            return u * t + 0.5 * a_max * t * t
        return trapezoid_distance(t - t_brake, v_max, a_max) - u * u / (2.0 * a_max)
    if t <= u / a_max:
        return u * t - 0.5 * a_max * t * t
    vp = 0.5 * (a_max * t + u)
    if vp <= v_max:
        return (vp * vp - u * u) / (2.0 * a_max) + vp * vp / (2.0 * a_max)
    t_coast = t - (v_max - u) / a_max - v_max / a_max
    return (v_max * v_max - u * u) / (2.0 * a_max) + v_max * v_max / (2.0 * a_max) + v_max * t_coast


def required_peak_speed(distance: float, t_s: float, a_max: float) -> float:
    """Smallest peak speed [m/s] of a rest-to-rest trapezoid with acceleration a_max covering
    ``distance`` in exactly ``t_s`` seconds: the root of v^2 / a - v t + d = 0; inf if t is too short."""
    d = abs(float(distance))
    if d == 0.0:
        return 0.0
    disc = t_s * t_s - 4.0 * d / a_max
    if t_s <= 0.0 or disc < 0.0:
        return math.inf
    return 0.5 * a_max * (t_s - math.sqrt(disc))


def _start_and_speed(
    pose_from: BasePose, p_world_to_xy: np.ndarray, limits: BaseMotionLimits, v_world_xy: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Where the profile starts (the base coasts at its velocity through the command latency), the vector and
    distance from there to the target, and the velocity component along it [m, m, m/s]."""
    p0 = pose_from.p_world_xy
    v = np.zeros(2) if v_world_xy is None else np.asarray(v_world_xy, dtype=float)[:2]
    p0 = p0 + v * limits.command_latency_s
    delta = np.asarray(p_world_to_xy, dtype=float)[:2] - p0
    distance = float(np.hypot(delta[0], delta[1]))
    u = float(v @ delta) / distance if distance > 1e-9 else 0.0
    return p0, delta, distance, u


def check_base_motion(
    pose_from: BasePose,
    p_world_to_xy: np.ndarray,
    yaw_to_rad: float,
    t_available_s: float,
    limits: BaseMotionLimits,
    v_world_xy: np.ndarray | None = None,
) -> BaseMotionCheck:
    """Can the base move from ``pose_from`` to (p_world_to_xy (2,), yaw_to_rad) within ``t_available_s``?

    v_world_xy: the base's current planar velocity (2,) [m/s]; None = at rest. distance_m is then measured
    from where the base coasts to during the command latency."""
    _, _, distance, u = _start_and_speed(pose_from, p_world_to_xy, limits, v_world_xy)
    yaw_error = abs(wrap_angle(yaw_to_rad - pose_from.yaw_rad))
    t_translate = trapezoid_time_from_speed(distance, u, limits.max_speed_mps, limits.max_accel_mps2)
    t_rotate = trapezoid_time(yaw_error, limits.max_yaw_rate_radps, limits.max_yaw_accel_radps2)
    t_required = limits.command_latency_s + max(t_translate, t_rotate)
    t_move = t_available_s - limits.command_latency_s
    return BaseMotionCheck(
        distance_m=distance,
        yaw_error_rad=yaw_error,
        t_translate_s=t_translate,
        t_rotate_s=t_rotate,
        t_required_s=t_required,
        t_available_s=float(t_available_s),
        feasible=t_required <= t_available_s,
        required_peak_speed_mps=required_peak_speed(distance, t_move, limits.max_accel_mps2),
        reachable_distance_m=trapezoid_distance_from_speed(t_move, u, limits.max_speed_mps, limits.max_accel_mps2),
    )


def reachable_pose(
    pose_from: BasePose,
    p_world_to_xy: np.ndarray,
    yaw_to_rad: float,
    t_available_s: float,
    limits: BaseMotionLimits,
    v_world_xy: np.ndarray | None = None,
) -> BasePose:
    """The pose the base reaches in ``t_available_s`` when it heads straight for the target at full limits
    (the target itself when the move is feasible); v_world_xy (2,) [m/s] as in check_base_motion."""
    t_move = max(t_available_s - limits.command_latency_s, 0.0)
    p0, delta, distance, u = _start_and_speed(pose_from, p_world_to_xy, limits, v_world_xy)
    d_reach = max(trapezoid_distance_from_speed(t_move, u, limits.max_speed_mps, limits.max_accel_mps2), 0.0)
    frac = 1.0 if distance <= d_reach or distance == 0.0 else d_reach / distance
    yaw_error = wrap_angle(yaw_to_rad - pose_from.yaw_rad)
    yaw_reach = trapezoid_distance(t_move, limits.max_yaw_rate_radps, limits.max_yaw_accel_radps2)
    yaw_step = float(np.clip(yaw_error, -yaw_reach, yaw_reach))
    p = p0 + frac * delta
    return BasePose(float(p[0]), float(p[1]), wrap_angle(pose_from.yaw_rad + yaw_step))


def predict_pursuit(
    p_world_xy: np.ndarray,
    v_world_xy: np.ndarray | None,
    p_world_to_xy: np.ndarray,
    t_s: float,
    limits: BaseMotionLimits,
    arrive_tolerance_m: float = 0.05,
    dt_s: float = 0.01,
    yaw_rad: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Planar position and velocity (2,), (2,) [m, m/s] of the base ``t_s`` seconds from now, when it pursues
    ``p_world_to_xy`` under navigation.nav_command's law: towards the target at min(v_max, sqrt(2 a (d - tol))),
    that velocity reached under the acceleration limit and taking effect ``limits.command_latency_s`` after it
    is commanded (the base holds v_world_xy, None: rest, through the first latency); the
    braking distance is shortened by the base's speed towards the target times the latency, as nav_command does.

    Unlike reachable_pose this keeps what the feasibility check ignores: a base running at the target too fast
    to stop there (stopping distance v^2 / (2 a) beyond it, plus v times the latency) overshoots it and walks
    back, and one running across the line drifts sideways while it turns. Forward Euler (trapezoidal position)
    at dt_s. With an executor model on the limits, the base follows that model instead (the end of pursuit_trajectory,
    its acceleration envelope in the frame of the heading yaw_rad [rad]; None: the line to the target)."""
    if limits.executor is not None:
        p, v = pursuit_trajectory(p_world_xy, v_world_xy, p_world_to_xy, t_s, limits, arrive_tolerance_m,
                                  dt_s=max(dt_s, 0.02), yaw_rad=yaw_rad)  # fmt: skip
        return p[-1].copy(), v[-1].copy()
    if not (math.isfinite(t_s) and t_s > 0.0):
        p = np.asarray(p_world_xy, dtype=float)[:2]
        v = np.zeros(2) if v_world_xy is None else np.asarray(v_world_xy, dtype=float)[:2]
        return p.copy(), v.copy()
    px, py = (float(c) for c in np.asarray(p_world_xy, dtype=float)[:2])
    vx, vy = (0.0, 0.0) if v_world_xy is None else (float(c) for c in np.asarray(v_world_xy, dtype=float)[:2])
    gx, gy = (float(c) for c in np.asarray(p_world_to_xy, dtype=float)[:2])
    v_max, a_max = limits.max_speed_mps, limits.max_accel_mps2
    n = max(int(math.ceil(t_s / dt_s)), 1)
    h = t_s / n
    delay = int(round(limits.command_latency_s / h))
    # Commands in flight: what the base tracks during the first latency is its current velocity.
    queue = [(vx, vy)] * delay
    dv_max = a_max * h
    for _ in range(n):
        dx, dy = gx - px, gy - py
        d = math.hypot(dx, dy)
        if d > arrive_tolerance_m:
            d_brake = d - arrive_tolerance_m
            d_brake -= max((vx * dx + vy * dy) / d, 0.0) * limits.command_latency_s
            s = min(v_max, math.sqrt(2.0 * a_max * max(d_brake, 0.0))) / d
            cmd = (dx * s, dy * s)
        else:
            cmd = (0.0, 0.0)
        if delay:
            queue.append(cmd)
            cmd = queue.pop(0)
        ex, ey = cmd[0] - vx, cmd[1] - vy
        e = math.hypot(ex, ey)
        if e > dv_max:
            ex, ey = ex * dv_max / e, ey * dv_max / e
        px += (vx + 0.5 * ex) * h
        py += (vy + 0.5 * ey) * h
        vx, vy = vx + ex, vy + ey
    return np.array([px, py]), np.array([vx, vy])


def nav_speed(distance_m: float, v_towards_mps: float, limits: BaseMotionLimits, arrive_tolerance_m: float) -> float:
    """navigation.nav_command's speed law [m/s]: min(v_max, sqrt(2 a d)) on the distance d [m] left beyond the
    tolerance after the latency at the base's speed towards the goal (v_towards_mps, >= 0 counts); 0 inside it."""
    if distance_m <= arrive_tolerance_m:
        return 0.0
    d_brake = distance_m - arrive_tolerance_m - max(v_towards_mps, 0.0) * limits.command_latency_s
    return min(limits.max_speed_mps, math.sqrt(2.0 * limits.max_accel_mps2 * max(d_brake, 0.0)))


def pursuit_trajectory(
    p_world_xy: np.ndarray,
    v_world_xy: np.ndarray | None,
    p_world_to_xy: np.ndarray,
    t_s: float,
    limits: BaseMotionLimits,
    arrive_tolerance_m: float = 0.05,
    dt_s: float = 0.02,
    yaw_rad: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (n + 1, 2) [m, m/s] of the base over t_s [s] in n equal steps of about dt_s under
    the limits' executor model (executor_model.py): nav_speed's law commanded at each step (the speed raised or
    lowered into the band of the mode navigation picks), realised after the model's dead time through its
    first-order velocity lag, inside its acceleration envelope in the heading frame (yaw_rad; None: the heading
    of the line to the goal, which the base faces while running there) and its speed cap. The base's velocity
    v_world_xy (2,) [m/s] (None: rest) is also its lagged reference at the start, and the commands in flight
    during the dead time are taken to hold it. Row 0 is the start."""
    model = limits.executor
    if model is None:
        raise ValueError("pursuit_trajectory needs limits with an executor model (ExecutorModel.base_limits)")
    p = np.asarray(p_world_xy, dtype=float)[:2].copy()
    v = np.zeros(2) if v_world_xy is None else np.asarray(v_world_xy, dtype=float)[:2].copy()
    if not (math.isfinite(t_s) and t_s > 0.0):
        return p[None, :], v[None, :]
    # Scalar arithmetic on the planar components: the planner calls this for every candidate each cycle, and
    # numpy's per-call overhead on 2-vectors was most of its cost.
    gx, gy = (float(c) for c in np.asarray(p_world_to_xy, dtype=float)[:2])
    px, py = float(p[0]), float(p[1])
    vx, vy = float(v[0]), float(v[1])
    n = max(int(math.ceil(t_s / dt_s - 1e-9)), 1)
    h = t_s / n
    delay = int(round(model.command_delay_s / h))
    queue = [(vx, vy)] * delay
    rx, ry = vx, vy  # the lagged velocity reference
    k_lag = 1.0 if model.velocity_lag_s <= 0.0 else 1.0 - math.exp(-h / model.velocity_lag_s)
    d0x, d0y = gx - px, gy - py
    heading = yaw_rad if yaw_rad is not None else (math.atan2(d0y, d0x) if math.hypot(d0x, d0y) > 1e-6 else 0.0)
    c, s = math.cos(heading), math.sin(heading)
    a_fwd, a_back, a_lat = model.max_accel_forward_mps2, model.max_accel_backward_mps2, model.max_accel_lateral_mps2
    v_cap = model.max_speed_mps
    rows = [(px, py, vx, vy)]
    for _ in range(n):
        dx, dy = gx - px, gy - py
        d = math.hypot(dx, dy)
        if d > arrive_tolerance_m:
            ux, uy = dx / d, dy / d
            speed = nav_speed(d, vx * ux + vy * uy, limits, arrive_tolerance_m)
            r = model.realised_speed(speed, model_band(model, speed))
            cmd = (ux * r, uy * r)
        else:
            cmd = (0.0, 0.0)
        if delay:
            queue.append(cmd)
            cmd = queue.pop(0)
        rx, ry = rx + k_lag * (cmd[0] - rx), ry + k_lag * (cmd[1] - ry)
        # accel_bound: the wanted rate (v_ref - v) / h clipped per heading-frame axis to the envelope.
        wx, wy = (rx - vx) / h, (ry - vy) / h
        fwd = min(max(c * wx + s * wy, -a_back), a_fwd)
        lat = min(max(-s * wx + c * wy, -a_lat), a_lat)
        nx, ny = vx + (c * fwd - s * lat) * h, vy + (s * fwd + c * lat) * h
        speed = math.hypot(nx, ny)
        if speed > v_cap:
            nx, ny = nx * (v_cap / speed), ny * (v_cap / speed)
        px, py = px + 0.5 * (vx + nx) * h, py + 0.5 * (vy + ny) * h
        vx, vy = nx, ny
        rows.append((px, py, vx, vy))
    out = np.array(rows)
    return out[:, :2].copy(), out[:, 2:].copy()


def model_band(model: ExecutorModel, speed_mps: float) -> tuple[float, float]:
    """The speed band (lo, hi) [m/s] of the locomotion mode navigation picks for a commanded speed (the
    model's bands: below the walk band's start slow walk, below the run band's start walk, else run)."""
    if speed_mps < model.walk_band_mps[0]:
        return model.slow_walk_band_mps
    if speed_mps < model.run_band_mps[0]:
        return model.walk_band_mps
    return model.run_band_mps


class BaseVelocityEstimator:
    """Planar base velocity from successive pelvis positions: the difference over the newest sample and the
    oldest one at most window_s older (a window rather than the last pair, so that pose jitter of the
    odometry is divided by the window, not by one command period). None until two samples are at least
    min_span_s apart, and again after a gap longer than window_s (the base is then unknown, not at rest)."""

    def __init__(self, window_s: float = 0.05, min_span_s: float = 0.005) -> None:
        if not (window_s > 0.0 and 0.0 < min_span_s <= window_s):
            raise ValueError(f"BaseVelocityEstimator needs 0 < min_span_s <= window_s, got {min_span_s!r}, {window_s!r}")
        self.window_s, self.min_span_s = float(window_s), float(min_span_s)
        self._samples: list[tuple[float, float, float]] = []

    def reset(self) -> None:
        self._samples.clear()

    def update(self, t_s: float, p_world_xy: np.ndarray) -> np.ndarray | None:
        """Add the position (2,) [m] at t_s [s]; the velocity estimate (2,) [m/s] or None."""
        x, y = (float(c) for c in np.asarray(p_world_xy, dtype=float)[:2])
        if self._samples and not t_s > self._samples[-1][0]:
            self._samples.clear()  # time went backwards (a reset clock): start over
        self._samples.append((float(t_s), x, y))
        while self._samples and t_s - self._samples[0][0] > self.window_s:
            self._samples.pop(0)
        t0, x0, y0 = self._samples[0]
        span = t_s - t0
        if span < self.min_span_s:
            return None
        return np.array([(x - x0) / span, (y - y0) / span])
