"""Swing-foot trajectories of the simulated G1's gait (sim/gait.py).

The swing foot moves from its lift-off pose to its (re-planned) foothold along a minimum-jerk path (Flash & Hogan
1985, "The coordination of arm movements", J. Neuroscience 5(7)): zero velocity and acceleration at lift-off and
touchdown, so the foot's momentum starts and ends smoothly. Its height follows 64 h (s (1 - s))^3: apex
``swing_height_m`` at mid-swing, zero vertical velocity, acceleration and jerk at both ends.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pipeline.frames import make_transform, rot_z, wrap_angle


class FootState(NamedTuple):
    """A foot on the ground plane: ankle position (2,) [m] and heading [rad]."""

    p_xy: np.ndarray
    yaw: float


def minimum_jerk(s: float) -> float:
    """Minimum-jerk blend 10 s^3 - 15 s^4 + 6 s^5 of s in [0, 1] (zero velocity and acceleration at the ends)."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def swing_height(phase: float, apex_m: float) -> float:
    """Height of the swing foot above its ground pose at a swing phase in [0, 1] [m]."""
    s = min(max(phase, 0.0), 1.0)
    return apex_m * 64.0 * (s * (1.0 - s)) ** 3


def foot_pose(foot: FootState, sole_depth_m: float, lift_m: float = 0.0) -> np.ndarray:
    """Ankle-roll pose (4, 4) of a flat foot at ``foot``, raised by ``lift_m``."""
    return make_transform(rot_z(foot.yaw), np.array([foot.p_xy[0], foot.p_xy[1], sole_depth_m + lift_m]))


def swing_foot_pose(lift: FootState, target: FootState, phase: float, sole_depth_m: float, apex_m: float) -> np.ndarray:
    """Ankle-roll pose (4, 4) of the swing foot at a swing phase in [0, 1] between lift-off and touchdown."""
    s = minimum_jerk(phase)
    p_xy = lift.p_xy + s * (target.p_xy - lift.p_xy)
    yaw = lift.yaw + s * wrap_angle(target.yaw - lift.yaw)
    return foot_pose(FootState(p_xy, yaw), sole_depth_m, swing_height(phase, apex_m))
