"""Time-optimal feasibility of moving the robot base (translation and yaw) into a target pose.

The base is modelled as an omnidirectional planar body whose translation and yaw are
driven independently and simultaneously, each by a rest-to-rest trapezoidal
(bang-coast-bang) profile under a speed and an acceleration limit. The time to reach
a pose is the command latency plus the slower of the two profiles. Starting from rest
is conservative when the robot already walks towards the target and optimistic when it
walks away; the limits are set well below SONIC's RUN mode (7.5 m/s) for that reason.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from pipeline.frames import wrap_angle, yaw_of_matrix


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
    """

    max_speed_mps: float = 3.0
    max_accel_mps2: float = 5.0
    max_yaw_rate_radps: float = 2.0
    max_yaw_accel_radps2: float = 6.0
    command_latency_s: float = 0.06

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


def check_base_motion(
    pose_from: BasePose,
    p_world_to_xy: np.ndarray,
    yaw_to_rad: float,
    t_available_s: float,
    limits: BaseMotionLimits,
) -> BaseMotionCheck:
    """Can the base move from ``pose_from`` to (p_world_to_xy (2,), yaw_to_rad) within ``t_available_s``?"""
    dx = float(p_world_to_xy[0]) - pose_from.x_m
    dy = float(p_world_to_xy[1]) - pose_from.y_m
    distance = math.hypot(dx, dy)
    yaw_error = abs(wrap_angle(yaw_to_rad - pose_from.yaw_rad))
    t_translate = trapezoid_time(distance, limits.max_speed_mps, limits.max_accel_mps2)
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
        reachable_distance_m=trapezoid_distance(t_move, limits.max_speed_mps, limits.max_accel_mps2),
    )


def reachable_pose(
    pose_from: BasePose, p_world_to_xy: np.ndarray, yaw_to_rad: float, t_available_s: float, limits: BaseMotionLimits
) -> BasePose:
    """The pose the base reaches in ``t_available_s`` when it heads straight for the target at full limits
    (the target itself when the move is feasible)."""
    t_move = max(t_available_s - limits.command_latency_s, 0.0)
    delta = np.asarray(p_world_to_xy, dtype=float)[:2] - pose_from.p_world_xy
    distance = float(np.hypot(delta[0], delta[1]))
    d_reach = trapezoid_distance(t_move, limits.max_speed_mps, limits.max_accel_mps2)
    frac = 1.0 if distance <= d_reach or distance == 0.0 else d_reach / distance
    yaw_error = wrap_angle(yaw_to_rad - pose_from.yaw_rad)
    yaw_reach = trapezoid_distance(t_move, limits.max_yaw_rate_radps, limits.max_yaw_accel_radps2)
    yaw_step = float(np.clip(yaw_error, -yaw_reach, yaw_reach))
    p = pose_from.p_world_xy + frac * delta
    return BasePose(float(p[0]), float(p[1]), wrap_angle(pose_from.yaw_rad + yaw_step))
