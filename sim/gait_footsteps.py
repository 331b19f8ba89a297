"""Footstep planner of the simulated G1's gait (sim/gait.py): step timing and footholds from SONIC's base reference.

- Step time: shortens with speed from the slow to the fast cadence, then with the step-length limit.
- Foothold: the swing foot lands beside where the base will be at touchdown, with the CoM half a stance ahead of it
  along the velocity (Raibert's neutral point, M. Raibert, "Legged robots that balance", MIT Press 1986), half the
  stance width to its side (widened while stepping sideways), inside the step-length, sideways-reach and
  foot-crossing limits measured in the stance foot's frame, the heading change limited by the hip yaw.
- Standing still, the foot furthest from its place under the base re-steps.
"""
from __future__ import annotations

import math

import numpy as np

from pipeline.frames import rot_z, wrap_angle
from sim.gait_legs import SIDES, Side
from sim.gait_swing import FootState


def other_side(side: Side) -> Side:
    return "right" if side == "left" else "left"


class FootstepPlanner:
    """Step timing and footholds. ``config``: sim.gait.GaitConfig; ``p_pelvis_com``: whole-body CoM in the pelvis frame at
    the ready pose (3,) [m]; ``sole_centre_x_m``: sole centre ahead of the ankle [m]; ``stance_width_m``: ankle spacing [m]."""

    def __init__(self, config, p_pelvis_com: np.ndarray, sole_centre_x_m: float, stance_width_m: float) -> None:
        self.config = config
        self.p_pelvis_com = np.asarray(p_pelvis_com, dtype=float)
        self.sole_centre_x_m = float(sole_centre_x_m)
        self.stance_width_m = float(stance_width_m)

    def step_time_s(self, speed_mps: float) -> float:
        """Step duration [s] (double support included) at a planar speed."""
        cfg = self.config
        blend = min(max(speed_mps / cfg.fast_speed_mps, 0.0), 1.0)
        t = cfg.step_time_slow_s + (cfg.step_time_fast_s - cfg.step_time_slow_s) * blend
        if speed_mps > 1e-6:
            t = min(t, cfg.max_step_length_m / speed_mps)
        return max(t, cfg.min_step_time_s)

    def nominal_foot(self, side: Side, p_base_xy: np.ndarray, yaw: float) -> np.ndarray:
        """Ankle position (2,) of a foot with its sole centre under the CoM of a base pose, half the width to its side."""
        sign = 1.0 if side == "left" else -1.0
        offset = np.array([self.p_pelvis_com[0] - self.sole_centre_x_m, self.p_pelvis_com[1] + sign * 0.5 * self.stance_width_m])
        return p_base_xy + rot_z(yaw)[:2, :2] @ offset

    def sole_centre(self, foot: FootState) -> np.ndarray:
        """Centre of a foot's sole on the ground (2,) [m]: its nominal ZMP."""
        x, y = self.sole_centre_xy(foot)
        return np.array([x, y])

    def sole_centre_xy(self, foot: FootState) -> tuple[float, float]:
        """``sole_centre`` as two floats (the gait calls it several times per step: scalar math, no arrays)."""
        yaw = float(foot.yaw)
        return (float(foot.p_xy[0]) + math.cos(yaw) * self.sole_centre_x_m,
                float(foot.p_xy[1]) + math.sin(yaw) * self.sole_centre_x_m)  # fmt: skip

    def needs_step(self, feet: dict[Side, FootState], p: np.ndarray, yaw: float, speed: float, yaw_rate: float) -> Side | None:
        """Which foot should step now (None: stand): moving, turning, or a foot too far from its place."""
        cfg = self.config
        worst, worst_err = None, 0.0
        for side in SIDES:
            err = float(np.linalg.norm(feet[side].p_xy - self.nominal_foot(side, p, yaw)))
            yaw_err = abs(wrap_angle(feet[side].yaw - yaw))
            score = max(err / cfg.restep_position_m, yaw_err / cfg.restep_yaw_rad)
            if score > worst_err:
                worst, worst_err = side, score
        if speed > cfg.start_speed_mps or abs(yaw_rate) > 0.2 or worst_err > 1.0:
            return worst or "left"
        return None

    def step_width(self, yaw: float, v: np.ndarray, step_time_s: float) -> float:
        """Lateral ankle distance at touchdown [m]: the stance width widened by one step's sideways travel, so that
        stepping sideways the trailing foot's closing step still leaves a full stance width."""
        return self.stance_width_m + abs(math.cos(yaw) * float(v[1]) - math.sin(yaw) * float(v[0])) * step_time_s

    def foothold(self, side: Side, stance: FootState, p: np.ndarray, yaw: float, v: np.ndarray, yaw_rate: float,
                 remaining_s: float, step_time_s: float) -> FootState:  # fmt: skip
        """Foothold of ``side`` landing in ``remaining_s`` [s], given the other foot's ``stance`` and the base reference
        (position p, heading yaw, velocity v, yaw rate) now. Scalar arithmetic on the planar vectors (called a few
        times per gait step)."""
        cfg = self.config
        yaw_land = yaw + yaw_rate * remaining_s
        stance_yaw = float(stance.yaw)
        foot_yaw = stance_yaw + min(max(wrap_angle(yaw_land - stance_yaw), -cfg.max_step_yaw_rad), cfg.max_step_yaw_rad)
        sign = 1.0 if side == "left" else -1.0
        cl, sl = math.cos(yaw_land), math.sin(yaw_land)
        px, py, vx, vy = float(p[0]), float(p[1]), float(v[0]), float(v[1])
        comx, comy = float(self.p_pelvis_com[0]), float(self.p_pelvis_com[1])
        # CoM at mid-stance: after the double support and half the swing of the next step.
        mid_stance_s = (0.5 + 0.5 * self.config.double_support_fraction) * step_time_s
        cx = px + vx * remaining_s + (cl * comx - sl * comy) + vx * mid_stance_s
        cy = py + vy * remaining_s + (sl * comx + cl * comy) + vy * mid_stance_s
        half = sign * 0.5 * (self.stance_width_m + abs(cl * vy - sl * vx) * step_time_s)
        sole_x, sole_y = cx - sl * half, cy + cl * half
        cf, sf = math.cos(foot_yaw), math.sin(foot_yaw)
        dx = sole_x - cf * self.sole_centre_x_m - float(stance.p_xy[0])
        dy = sole_y - sf * self.sole_centre_x_m - float(stance.p_xy[1])
        c, s = math.cos(stance_yaw), math.sin(stance_yaw)
        rel0 = min(max(c * dx + s * dy, -cfg.max_step_length_m), cfg.max_step_length_m)
        lateral = min(max(sign * (c * dy - s * dx), cfg.min_foot_separation_m), self.stance_width_m + cfg.max_lateral_step_m)
        rel1 = sign * lateral
        return FootState(np.array([float(stance.p_xy[0]) + (c * rel0 - s * rel1), float(stance.p_xy[1]) + (s * rel0 + c * rel1)]),
                         foot_yaw)  # fmt: skip
