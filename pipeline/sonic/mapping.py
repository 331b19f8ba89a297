"""Map the task-space command u_plan (paper eq. planner_command) onto SONIC's planner message."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.frames import matrix_to_quat_wxyz, rot_z
from pipeline.planning.command import LocomotionMode, TaskSpaceCommand
from pipeline.planning.command import mode_for_speed as command_mode_for_speed
from pipeline.robot import RUN_MAX_MPS, SLOW_WALK_MIN_MPS
from pipeline.sonic.protocol import PlannerMessage

# SONIC's speed bands [m/s] are pipeline.robot's (REFERENCE_NUMBERS.md); below the slow walk is IDLE.
IDLE_BELOW_MPS = SLOW_WALK_MIN_MPS
__all__ = [
    "IDLE_BELOW_MPS", "RUN_MAX_MPS", "MappingConfig", "MappingError", "mode_for_speed", "task_command_to_planner",
    "vr_targets_from_poses",
]


class MappingError(ValueError):
    """A task-space command that cannot be expressed as a SONIC planner message."""


@dataclass(frozen=True, kw_only=True)
class MappingConfig:
    """How u_plan becomes a planner message.

    planner_yaw_in_world_rad: heading of SONIC's planner frame in our world frame [rad]; SONIC
        fixes its planner frame at the heading it had when control started, and our robot starts
        facing world +x, so 0 by default. Directions are rotated world -> planner by -this angle.
    mode_from_speed: if True pick the mode from nav.speed_mps with `mode_for_speed` instead of
        trusting nav.mode [-]
    send_vr_targets: include vr_position / vr_orientation / vr_compliance (hybrid 3-point mode) [-]
    min_direction_norm: below this norm a direction counts as zero [-]
    """

    planner_yaw_in_world_rad: float = 0.0
    mode_from_speed: bool = False
    send_vr_targets: bool = True
    min_direction_norm: float = 1e-6


def mode_for_speed(speed_mps: float) -> LocomotionMode:
    """SONIC's locomotion band for a planar speed [m/s]: IDLE below 0.1, SLOW_WALK to 0.8,
    WALK to 2.5, RUN above (RUN covers up to 7.5 m/s; faster is clamped by safety)."""
    try:
        return command_mode_for_speed(speed_mps, idle_below_mps=IDLE_BELOW_MPS)
    except ValueError as exc:
        raise MappingError(str(exc)) from None


def _planar_unit(v: np.ndarray, min_norm: float) -> np.ndarray | None:
    planar = np.array([v[0], v[1], 0.0], dtype=float)
    n = float(np.hypot(planar[0], planar[1]))
    if not np.isfinite(n) or n < min_norm:
        return None
    return planar / n


def _pose_point(T: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise MappingError(f"{name} must be a (4, 4) transform, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise MappingError(f"{name} contains non-finite values")
    return T[:3, 3], matrix_to_quat_wxyz(T[:3, :3])


def vr_targets_from_poses(
    T_pelvis_left_wrist: np.ndarray, T_pelvis_right_wrist: np.ndarray, T_pelvis_head: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(vr_position (9,), vr_orientation (12,) wxyz) in SONIC's order: left, right, head."""
    positions, quats = [], []
    for T, name in (
        (T_pelvis_left_wrist, "T_pelvis_left_wrist"),
        (T_pelvis_right_wrist, "T_pelvis_right_wrist"),
        (T_pelvis_head, "T_pelvis_head"),
    ):
        p, q = _pose_point(T, name)
        positions.append(p)
        quats.append(q)
    return np.concatenate(positions), np.concatenate(quats)


def task_command_to_planner(cmd: TaskSpaceCommand, config: MappingConfig = MappingConfig()) -> PlannerMessage:
    """u_plan -> SONIC planner message.

    facing: planar unit vector (world -> planner frame); movement: planar unit vector, or the
    facing when standing / when the movement is zero (SONIC normalises both); speed: -1 (mode
    default) in IDLE, else nav.speed_mps; height: base_height_m; VR targets from the three poses.
    """
    nav = cmd.nav
    R_planner_world = rot_z(-config.planner_yaw_in_world_rad)
    facing_world = np.asarray(nav.facing_world, dtype=float).reshape(-1)
    movement_world = np.asarray(nav.movement_world, dtype=float).reshape(-1)
    if facing_world.shape != (3,) or movement_world.shape != (3,):
        raise MappingError(
            f"nav directions must be (3,), got facing {facing_world.shape}, movement {movement_world.shape}"
        )
    facing = _planar_unit(R_planner_world @ facing_world, config.min_direction_norm)
    if facing is None:
        raise MappingError(f"nav.facing_world must be a non-zero finite planar vector, got {facing_world}")

    speed_mps = float(nav.speed_mps)
    if not np.isfinite(speed_mps) or speed_mps < 0.0:
        raise MappingError(f"nav.speed_mps must be finite and >= 0, got {nav.speed_mps!r}")
    if config.mode_from_speed:
        mode = mode_for_speed(speed_mps)
    else:
        try:
            mode = LocomotionMode(int(nav.mode))
        except ValueError:
            valid = ", ".join(f"{m.name}={m.value}" for m in LocomotionMode)
            raise MappingError(f"unknown nav.mode {nav.mode!r}; valid: {valid}") from None

    movement = _planar_unit(R_planner_world @ movement_world, config.min_direction_norm)
    if mode == LocomotionMode.IDLE or movement is None:
        movement = facing
    speed = -1.0 if mode == LocomotionMode.IDLE else speed_mps

    height = float(cmd.base_height_m)
    if not np.isfinite(height):
        raise MappingError(f"base_height_m must be finite, got {cmd.base_height_m!r}")

    vr_position = vr_orientation = vr_compliance = None
    if config.send_vr_targets:
        vr_position, vr_orientation = vr_targets_from_poses(
            cmd.T_pelvis_left_wrist, cmd.T_pelvis_right_wrist, cmd.T_pelvis_head
        )
        vr_compliance = np.asarray(cmd.compliance, dtype=float)
        if vr_compliance.shape != (3,):
            raise MappingError(f"compliance must have 3 values, got {vr_compliance.shape}")

    return PlannerMessage(
        mode=int(mode),
        movement=movement,
        facing=facing,
        speed=speed,
        height=height,
        vr_position=vr_position,
        vr_orientation=vr_orientation,
        vr_compliance=vr_compliance,
    )
