"""The task-space command u_plan (paper eq. planner_command) handed from the planner to the SONIC mapping."""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from pipeline.robot import RUN_MAX_MPS, SLOW_WALK_MAX_MPS, SLOW_WALK_MIN_MPS, WALK_MAX_MPS

__all__ = [
    "RUN_MAX_MPS", "SLOW_WALK_MAX_MPS", "SLOW_WALK_MIN_MPS", "WALK_MAX_MPS", "LocomotionMode", "NavCommand",
    "TaskSpaceCommand", "mode_for_speed",
]


class LocomotionMode(IntEnum):
    """SONIC's locomotion modes used by this project (the `mode` field of the planner topic)."""

    IDLE = 0
    SLOW_WALK = 1
    WALK = 2
    RUN = 3


# SONIC's speed bands [m/s] (slow walk 0.1-0.8, walk 0.8-2.5, run 2.5-7.5) live in pipeline.robot.


def mode_for_speed(speed_mps: float, idle_below_mps: float = SLOW_WALK_MIN_MPS) -> LocomotionMode:
    """SONIC locomotion band for a planar speed [m/s].

    idle_below_mps: speeds below this are IDLE. The planner passes 0 so that a small nonzero
    command (turning in place) still gets a walking mode.
    """
    speed = float(speed_mps)
    if not math.isfinite(speed):
        raise ValueError(f"speed must be finite, got {speed_mps!r}")
    if speed < idle_below_mps or speed <= 0.0:
        return LocomotionMode.IDLE
    if speed < SLOW_WALK_MAX_MPS:
        return LocomotionMode.SLOW_WALK
    if speed < WALK_MAX_MPS:
        return LocomotionMode.WALK
    return LocomotionMode.RUN


@dataclass(frozen=True, kw_only=True)
class NavCommand:
    """Planar navigation command u_nav, world (odom) frame, x forward / y left / z up.

    movement_world: desired planar movement direction (3,), unit or zero when standing [-]
    facing_world: desired facing direction (3,), unit, z = 0 [-]
    speed_mps: commanded planar speed [m/s], >= 0
    mode: locomotion mode chosen from the needed speed
    """

    movement_world: np.ndarray
    facing_world: np.ndarray
    speed_mps: float
    mode: LocomotionMode


@dataclass(frozen=True, kw_only=True)
class TaskSpaceCommand:
    """u_plan = (T_head, T_wrist^L, T_wrist^R, h_base, u_nav).

    The three poses are SONIC's VR 3-point targets expressed in the current pelvis (root)
    frame, as homogeneous transforms (4, 4): the "head" point is torso_link + SONIC_HEAD_OFFSET_M
    and the wrist points are the wrist_yaw_link bodies + SONIC_LEFT/RIGHT_WRIST_OFFSET_M (pipeline.robot).

    T_pelvis_head: head (torso) target pose (4, 4)
    T_pelvis_left_wrist: left wrist target pose (4, 4)
    T_pelvis_right_wrist: right (racket) wrist target pose (4, 4)
    base_height_m: desired pelvis height h_base [m]
    nav: navigation command u_nav
    compliance: VR compliance for left arm, right arm, head (3,) [-]
    t_s: time the command refers to [s]
    """

    T_pelvis_head: np.ndarray
    T_pelvis_left_wrist: np.ndarray
    T_pelvis_right_wrist: np.ndarray
    base_height_m: float
    nav: NavCommand
    compliance: tuple[float, float, float] = (0.5, 0.5, 0.0)
    t_s: float = 0.0
