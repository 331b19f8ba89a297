"""SONIC-faithful executor: SONIC's base response (sim.sonic_base) and the G1's arm actuation under SONIC (sim.sonic_arms).

Consumes the same decoded `planner` messages as the ideal stand-in (sim.executor.WholeBodyExecutor)
and differs from it where a G1 under SONIC differs:

- Base: 10 Hz replanning, 2-frame look-ahead, 160 ms cross-fade, SONIC's root and heading springs,
  SONIC's gamepad speed bands, the G1's 2 m/s cap, acceleration envelope and yaw limits, seeded
  timing jitter. ``height`` counts only in squat/kneel modes; walking and running keep SONIC's
  standing height. The legs still hold the stand-in's symmetric stance (stepping legs are a
  separate module).
- Arms and waist: SONIC's PD gains (armature x (2 pi 10 Hz)^2, damping ratio 2), per-motor
  torque-speed curves, the joint reference limited to the motors' no-load speeds. The policy's
  50 Hz targets lead the joint (SONIC's policy is trained to track with these soft gains); that lead
  is modelled by the stand-in's documented feed-forward: a second-order hold of the 50 Hz IK
  reference, the PD's velocity feed-forward and the computed torque M(q) qdd_ref + c(q, qd) of the
  reference, all inside the torque-speed clamp.
- Commands reach the arms at the next 50 Hz policy tick (the latest message wins); there is no extra
  fixed latency: the base's delay comes from the planner thread, look-ahead and cross-fade.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from pipeline.frames import matrix_to_quat_wxyz, rot_z
from pipeline.kinematics.g1 import G1Kinematics, IkConfig
from pipeline.sonic.protocol import PlannerMessage
from sim.executor import ExecutorConfig, WholeBodyExecutor
from sim.scene import UPPER_BODY_JOINTS
from sim.sonic_arms import TorqueSpeedLimiter, configure_servos, motor_for_joint
from sim.sonic_base import SonicBase, SonicBaseConfig

log = logging.getLogger(__name__)

# The base is driven kinematically (its pose and twist are written every step), but inside a physics step its free
# joint integrates like any body: the whole robot would fall freely for that step and the arms would feel no gravity
# against it, so the actuator-routed gravity compensation would lift them (0.1-0.2 rad with SONIC's soft gains). A
# large armature on the base's six DOFs makes its in-step acceleration negligible (343 N of weight: < 0.04 m/s^2).
BASE_DOF_ARMATURE = 1.0e4  # [kg] and [kg m^2]


def _upper_body_defaults() -> ExecutorConfig:
    """The stand-in's upper-body settings with the feed-forward on (the policy's lead, see the module docstring) and
    no reference speed limit of its own: the motors' no-load speeds limit the reference instead."""
    return ExecutorConfig(torque_feedforward=True, max_ref_speed_radps=math.inf, ik=IkConfig(max_iterations=12, max_step_rad=0.4))


@dataclass(frozen=True, kw_only=True)
class SonicExecutorConfig:
    """base: SONIC's base response (sim.sonic_base.SonicBaseConfig, every default sourced there);
    upper_body: IK, reference hold and feed-forward of the waist and arms (sim.executor.ExecutorConfig; its
        latency and base fields are unused here); torque_feedforward on by default: the policy's lead
    """

    base: SonicBaseConfig = field(default_factory=SonicBaseConfig)
    upper_body: ExecutorConfig = field(default_factory=_upper_body_defaults)


class SonicExecutor(WholeBodyExecutor):
    """A G1 under SONIC on a SimWorld; use ``pre_step`` as the world's controller.

    Constructing it rewrites the world's upper-body servos (gains, torque clamps) to SONIC's and gives the
    kinematic base a large armature (BASE_DOF_ARMATURE).
    """

    kind = "sonic"

    def __init__(self, world, config: SonicExecutorConfig | None = None, kinematics: G1Kinematics | None = None) -> None:
        self.sonic_config = config or SonicExecutorConfig()
        self.base = SonicBase(self.sonic_config.base)
        m = world.model
        motors = [motor_for_joint(n) for n in UPPER_BODY_JOINTS]
        act = np.array([m.actuator(n.removesuffix("_joint")).id for n in UPPER_BODY_JOINTS])
        jnt = np.array([m.joint(n).id for n in UPPER_BODY_JOINTS])
        configure_servos(m, UPPER_BODY_JOINTS, act, jnt, motors)
        base_dof = int(m.joint("floating_base_joint").dofadr[0])
        m.dof_armature[base_dof : base_dof + 6] = BASE_DOF_ARMATURE
        self.motors = motors
        self._limiter = TorqueSpeedLimiter(jnt, m.jnt_dofadr[jnt], motors)
        super().__init__(world, self.sonic_config.upper_body, kinematics)  # reads the new gains
        self._ref_speed = np.full(len(world.joint_names), np.inf)
        self._ref_speed[self._upper] = [mo.no_load_speed_radps for mo in motors]

    def reset(self, p_world_base_xy: np.ndarray | None = None, yaw_rad: float = 0.0) -> None:
        self.base.reset(p_world_base_xy, yaw_rad, t_s=self.world.t_s)
        super().reset(p_world_base_xy, yaw_rad)

    def receive_message(self, msg: PlannerMessage, t_s: float) -> None:
        """The planner thread and the policy both read the latest message."""
        self.base.receive(msg, t_s)
        self.active = msg
        self._last_receipt_s = t_s

    def pre_step(self, world) -> None:
        """One physics step: the base's planner and envelope, legs, 50 Hz upper-body targets, torque clamps."""
        t, dt = world.t_s, world.timestep_s
        cfg = self.config
        if self.active is not None and t - self._last_receipt_s > self.sonic_config.base.command_timeout_s:
            log.info("no planner message for %.2f s: IDLE", t - self._last_receipt_s)
            self.active = None
        b = self.base
        b.step(t, dt)
        self._p_xy, self._v_xy = b.p_xy, b.v_xy
        self._yaw, self._yaw_rate = b.yaw_rad, b.yaw_rate_radps
        self._height, self._vz = b.height_m, b.vz_mps
        self._write_base_and_legs(world)
        period = 1.0 / cfg.ik_rate_hz
        if t >= self._next_ik_s:
            self._next_ik_s = t + period - 1e-9
            q_new = self._solve_upper_body()
            step = np.minimum(cfg.max_ref_speed_radps, self._ref_speed) * period
            q_new = self.q_target + np.clip(q_new - self.q_target, -step, step)
            dq_new = (q_new - self.q_target) / period
            a_max = cfg.max_ref_accel_radps2
            self._ddq_target = np.clip((dq_new - self._dq_target) / period, -a_max, a_max)
            self._dq_target = dq_new
            self.q_target = q_new
            self._t_ik_s = t
        self._limiter.apply(world.model, world.data)
        world.data.ctrl[self._act] = self._servo_targets(world, t, period)

    def g1_debug_state(self) -> dict:
        """The ideal's g1_debug map, with ``base_trans_target`` / ``base_quat_target`` the planner's reference."""
        state = super().g1_debug_state()
        b = self.base
        state["base_trans_target"] = [float(b.p_ref_xy[0]), float(b.p_ref_xy[1]), float(b.height_m)]
        state["base_quat_target"] = matrix_to_quat_wxyz(rot_z(b.yaw_ref_rad)).tolist()
        return state

    @property
    def base_speed_mps(self) -> float:
        return float(math.hypot(*self.base.v_xy))
