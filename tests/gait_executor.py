"""Test fake: the sonic executor with sim.gait's stepping legs driving the pelvis and the legs (planted feet).

Only for the robot-state tests: engineer hB wires the gait into sim/sonic_executor.py itself; until then this
gives the estimator an executor whose feet are planted while its pelvis walks, with the world's truth to test
against. The gait runs every ``gait_period_s`` (the pose and legs are held, with their velocities, in between).
"""
from __future__ import annotations

import numpy as np

from pipeline.frames import matrix_to_quat_wxyz, so3_log
from sim.gait import LEG_JOINT_NAMES, BaseReference, GaitGenerator
from sim.sonic_executor import SonicExecutor


class GaitSonicExecutor(SonicExecutor):
    """SonicExecutor whose pelvis pose and leg joints come from sim.gait (feet planted while they stand)."""

    plants_feet = True

    def __init__(self, world, *args, gait_period_s: float = 0.004, **kwargs) -> None:
        self._gait: GaitGenerator | None = None
        self._gait_period_s = gait_period_s
        self._gait_needs_reset = True
        super().__init__(world, *args, **kwargs)
        self._gait = GaitGenerator(self.kin)
        self._leg_idx = np.array([world.joint_names.index(n) for n in LEG_JOINT_NAMES])
        self._gait_needs_reset = True
        self.reset()

    def reset(self, p_world_base_xy=None, yaw_rad: float = 0.0) -> None:
        self._gait_needs_reset = True
        super().reset(p_world_base_xy, yaw_rad)

    def _write_base_and_legs(self, world) -> None:
        if self._gait is None:  # during the parent's construction
            super()._write_base_and_legs(world)
            return
        t = world.t_s
        ref = BaseReference(p_world_xy=np.array(self._p_xy, dtype=float), yaw_rad=float(self._yaw),
                            v_world_xy=np.array(self._v_xy, dtype=float), yaw_rate_radps=float(self._yaw_rate))  # fmt: skip
        if self._gait_needs_reset:
            self._gait.reset(ref, t)
            state = self._gait.update(t, ref)
            self._gait_needs_reset = False
            self._t_gait = t
            self._T_prev, self._q_prev = state.T_world_pelvis, state.q_legs
            self._v_base, self._w_base, self._dq_legs = np.zeros(3), np.zeros(3), np.zeros(12)
        elif t - self._t_gait >= self._gait_period_s - 1e-9:
            state = self._gait.update(t, ref, world.joint_q())
            dt = t - self._t_gait
            self._t_gait = t
            self._v_base = (state.T_world_pelvis[:3, 3] - self._T_prev[:3, 3]) / dt
            self._w_base = so3_log(self._T_prev[:3, :3].T @ state.T_world_pelvis[:3, :3]) / dt
            self._dq_legs = (state.q_legs - self._q_prev) / dt
            self._T_prev, self._q_prev = state.T_world_pelvis, state.q_legs
        T = self._T_prev
        world.set_base_state(T[:3, 3].copy(), matrix_to_quat_wxyz(T[:3, :3]), self._v_base, self._w_base)
        world.data.qpos[world.joint_qadr[self._leg_idx]] = self._q_prev
        world.data.qvel[world.joint_dadr[self._leg_idx]] = self._dq_legs
