"""u_nav: the planar navigation command towards a base goal, saturated so that the base can still stop there.

The speed is min(v_max, sqrt(2 a d)) with d the distance left after the command latency at the
base's measured speed towards the goal (a command takes effect that much later, so braking on the
distance now would run the base v * latency past the goal), and within a_max * dt of the previous
command (without an executor model: the model's lag and envelope shape the response instead). The
mode comes from the executor model's speed bands when the limits carry one. base_motion.predict_pursuit simulates this same law to predict where the base will be.
"""
from __future__ import annotations

import math

import numpy as np

from pipeline.frames import wrap_angle, yaw_of_matrix
from pipeline.planning.base_motion import BaseMotionLimits, model_band, nav_speed
from pipeline.planning.command import LocomotionMode, NavCommand
from pipeline.planning.command import mode_for_speed as command_mode_for_speed
from pipeline.planning.targets_config import TargetConfig


def mode_for_speed(speed_mps: float, limits: BaseMotionLimits | None = None) -> LocomotionMode:
    """SONIC locomotion band for a commanded planar speed [m/s] (IDLE only at zero, so that
    turning in place gets a walking mode); with an executor model on the limits, the model's bands
    (a speed below its walk band walks slowly, below its run band walks, else runs)."""
    model = None if limits is None else limits.executor
    if model is None or speed_mps <= 0.0:
        return command_mode_for_speed(speed_mps, idle_below_mps=0.0)
    band = model_band(model, speed_mps)
    if band == model.slow_walk_band_mps:
        return LocomotionMode.SLOW_WALK
    return LocomotionMode.WALK if band == model.walk_band_mps else LocomotionMode.RUN


def nav_command(
    T_world_pelvis: np.ndarray,
    p_world_goal_xy: np.ndarray | None,
    psi_goal_rad: float | None,
    config: TargetConfig,
    limits: BaseMotionLimits,
    previous: NavCommand | None = None,
    dt_s: float | None = None,
    v_world_base_xy: np.ndarray | None = None,
) -> NavCommand:
    """u_nav towards a planar goal (2,) [m] and heading [rad] (None: hold position / heading).

    v_world_base_xy: the base's measured planar velocity (2,) [m/s] (None: unknown, no latency braking);
    previous / dt_s: the previous command and the time since it [s] (acceleration limit)."""
    yaw_now = yaw_of_matrix(T_world_pelvis[:3, :3])
    psi = yaw_now if psi_goal_rad is None else float(psi_goal_rad)
    facing = np.array([math.cos(psi), math.sin(psi), 0.0])
    movement = np.zeros(3)
    speed = 0.0
    if p_world_goal_xy is not None:
        delta = np.asarray(p_world_goal_xy, dtype=float)[:2] - T_world_pelvis[:2, 3]
        distance = float(np.hypot(delta[0], delta[1]))
        if distance > config.arrive_tolerance_m:
            movement = np.array([delta[0] / distance, delta[1] / distance, 0.0])
            v_towards = 0.0
            if v_world_base_xy is not None:
                v_towards = float(np.asarray(v_world_base_xy, dtype=float)[:2] @ movement[:2])
            speed = nav_speed(distance, v_towards, limits, config.arrive_tolerance_m)
    if previous is not None and dt_s is not None and limits.executor is None:
        # Ramp the command at the acceleration limit (an executor model's own lag and envelope do that instead).
        speed = min(speed, previous.speed_mps + limits.max_accel_mps2 * max(dt_s, 0.0))
    mode = mode_for_speed(speed, limits)
    if speed == 0.0 and abs(wrap_angle(psi - yaw_now)) > config.yaw_tolerance_rad:
        # Turning in place: a stepping mode with no movement, at the band's slowest speed.
        mode, speed, movement = LocomotionMode.SLOW_WALK, config.turn_speed_mps, np.zeros(3)
    return NavCommand(movement_world=movement, facing_world=facing, speed_mps=float(speed), mode=mode)
