"""SONIC-faithful executor: SONIC's base response (sim.sonic_base) and the G1's arm actuation under SONIC (sim.sonic_arms).

Consumes the same decoded `planner` messages as the ideal stand-in (sim.executor.WholeBodyExecutor)
and differs from it where a G1 under SONIC differs:

- Base: 10 Hz replanning, 2-frame look-ahead, 160 ms cross-fade, SONIC's root and heading springs,
  SONIC's gamepad speed bands, the G1's 2 m/s cap, acceleration envelope and yaw limits, seeded
  timing jitter. ``height`` counts only in squat/kneel modes; walking and running keep SONIC's
  standing height.
- Legs: SONIC's root reference drives the stepping gait (sim.gait): footsteps, a LIPM/DCM centre of
  mass, swing feet and leg IK. Each physics step the pelvis pose (bob, sway, lean) and the 12 leg
  joints are the gait's, written kinematically; a stance foot stays where it landed (world FK of the
  MuJoCo model), and the head camera rides on that pelvis.
- Falls: sim.feasibility.FeasibilityMonitor follows the whole-body motion (racket included); when its
  ZMP stays outside the support polygon too long, ``fell`` latches (the trial ends with outcome
  ``fell``, sim.referee). The robot is not made to topple: the latch is the outcome.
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

from pipeline.frames import invert_transform, make_transform, matrix_to_quat_wxyz, quat_wxyz_to_matrix, rot_z, so3_log
from pipeline.kinematics.g1 import G1Kinematics, IkConfig
from pipeline.sonic.protocol import PlannerMessage
from sim.executor import ExecutorConfig, WholeBodyExecutor, contiguous
from sim.feasibility import FeasibilityConfig, FeasibilityMonitor, FeasibilityState
from sim.gait import LEG_JOINT_NAMES, BaseReference, GaitConfig, GaitGenerator, GaitState
from sim.sonic_kinematics import REACH_SEED_POSTURE, ArmIkSettings, SimG1Kinematics
from sim.scene import UPPER_BODY_JOINTS
from sim.sonic_arms import TorqueSpeedLimiter, configure_servos, motor_for_joint
from sim.sonic_base import SonicBase, SonicBaseConfig

log = logging.getLogger(__name__)
_ARM = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll", "wrist_pitch", "wrist_yaw")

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
    gait: the stepping legs (sim.gait.GaitConfig, every default sourced there)
    feasibility: the fall criterion (sim.feasibility.FeasibilityConfig, sourced there)
    gait_every: the gait runs and writes the pelvis and legs every n-th physics step [-] (2: 500 Hz); in between,
        MuJoCo integrates the written pelvis and leg velocities (a stance foot moves by at most a dt^2 / 2, < 0.1 mm)
    feasibility_every: the fall monitor sees every n-th gait update [-] (1: all, 500 Hz at the defaults)
    arm_ik, waist_ik: the executor's own IK settings (sim.sonic_kinematics; the waist tracks the head point)
    """

    base: SonicBaseConfig = field(default_factory=SonicBaseConfig)
    upper_body: ExecutorConfig = field(default_factory=_upper_body_defaults)
    gait: GaitConfig = field(default_factory=GaitConfig)
    feasibility: FeasibilityConfig = field(default_factory=FeasibilityConfig)
    gait_every: int = 2
    feasibility_every: int = 1
    arm_ik: ArmIkSettings = field(default_factory=ArmIkSettings)
    waist_ik: ArmIkSettings = field(default_factory=lambda: ArmIkSettings(max_iterations=4, rotation_weight=1.0))


class SonicExecutor(WholeBodyExecutor):
    """A G1 under SONIC on a SimWorld; use ``pre_step`` as the world's controller.

    Constructing it rewrites the world's upper-body servos (gains, torque clamps) to SONIC's and gives the
    kinematic base a large armature (BASE_DOF_ARMATURE).
    """

    kind = "sonic"
    plants_feet = True  # the gait's stance feet stay where they landed: the pipeline's leg odometry applies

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
        kinematics = kinematics or G1Kinematics.from_mjcf(world.info.g1_path)  # ``kin``: for the pipeline's side only
        # The executor's own model and IK (sim.sonic_kinematics): legs, arms, waist, fall monitor.
        self.sim_kin = SimG1Kinematics(world.info.g1_path, tuple(world.joint_names))
        self.gait = GaitGenerator(self.sim_kin, self.sonic_config.gait)
        self.monitor = FeasibilityMonitor(self.sim_kin, self.sonic_config.feasibility, self.gait.foot)
        sk = self.sim_kin
        self._ik_right = np.array([sk.joint_index(f"right_{j}_joint") for j in _ARM])
        self._ik_left = np.array([sk.joint_index(f"left_{j}_joint") for j in _ARM])
        self._ik_waist = np.array([sk.joint_index(f"waist_{j}_joint") for j in ("yaw", "roll", "pitch")])
        self._leg_q = np.array([world.joint_names.index(n) for n in LEG_JOINT_NAMES])
        self._leg_qpos_ix = contiguous(world.joint_qadr[self._leg_q])  # slices where contiguous (Unitree's MJCF)
        self._leg_qvel_ix = contiguous(world.joint_dadr[self._leg_q])
        self._q_ix = contiguous(world.joint_qadr)
        self.gait_state: GaitState | None = None
        self.feasibility_state: FeasibilityState | None = None
        self._gait_reset_pending = True
        super().__init__(world, self.sonic_config.upper_body, kinematics)  # reads the new gains
        self._ref_speed = np.full(len(world.joint_names), np.inf)
        self._ref_speed[self._upper] = [mo.no_load_speed_radps for mo in motors]
        self._q_contact_seed = self.sim_kin.q_from_named(REACH_SEED_POSTURE)[self._ik_right]

    # --- the executor's own upper-body IK (sim.sonic_kinematics) ------------------------------------------
    def _rest_q(self) -> np.ndarray:
        return self.sim_kin.ready_q()

    def _solve_vr_targets(self, targets: list[np.ndarray]) -> np.ndarray:
        """As the stand-in's, with the executor's own kinematics (sim.sonic_kinematics), not the pipeline's."""
        sk, cfg = self.sim_kin, self.sonic_config
        q = sk.solve_dls("sonic_head", targets[2], self.q_target.copy(), self._ik_waist, cfg.waist_ik).q_joints
        q = self._solve_right_arm(q, targets[1])
        return sk.solve_dls("sonic_left_wrist", targets[0], q, self._ik_left, cfg.arm_ik).q_joints

    def _solve_right_arm(self, q: np.ndarray, T_pelvis_target: np.ndarray) -> np.ndarray:
        hold = self.config
        sk, settings = self.sim_kin, self.sonic_config.arm_ik
        T_torso_target = invert_transform(sk.frame_pose(q, "torso_link")) @ T_pelvis_target
        if self._arm_anchor is not None:
            dp = float(np.linalg.norm(T_torso_target[:3, 3] - self._arm_anchor[:3, 3]))
            dr = float(np.linalg.norm(so3_log(self._arm_anchor[:3, :3].T @ T_torso_target[:3, :3])))
            if dp < hold.arm_hold_position_m and dr < hold.arm_hold_rotation_rad:
                q = q.copy()
                q[self._ik_right] = self._arm_q_hold
                return q
        w = settings.rotation_weight
        best = sk.solve_dls("sonic_right_wrist", T_pelvis_target, q, self._ik_right, settings)
        best_cost = best.position_error_m + w * best.rotation_error_rad
        if best_cost > hold.arm_reseed_cost:
            seed = q.copy()
            seed[self._ik_right] = self._q_contact_seed
            alt = sk.solve_dls("sonic_right_wrist", T_pelvis_target, seed, self._ik_right, settings)
            if alt.position_error_m + w * alt.rotation_error_rad < best_cost - 0.01:
                best = alt
        self._arm_anchor = T_torso_target
        self._arm_q_hold = best.q_joints[self._ik_right].copy()
        return best.q_joints

    def reset(self, p_world_base_xy: np.ndarray | None = None, yaw_rad: float = 0.0) -> None:
        self.base.reset(p_world_base_xy, yaw_rad, t_s=self.world.t_s)
        self.monitor.reset()
        self.feasibility_state = None  # as a new executor: no stale ZMP margin shown before the monitor's next update
        self._gait_reset_pending = True  # the gait stands up under the new base at the next write
        self._monitor_count = 0
        self._gait_count = 0
        super().reset(p_world_base_xy, yaw_rad)

    @property
    def fell(self) -> bool:
        """The fall criterion fired since the last reset (latched)."""
        return self.monitor.fell

    @property
    def fall_time_s(self) -> float | None:
        return self.monitor.fall_time_s

    def footsteps(self) -> dict:
        """Planted and planned feet for display: ``planted`` [(side, (x, y, z), yaw)], ``planned`` [(side, (x, y, z))],
        ``swing`` (side or None), world frame [m, rad]."""
        st = self.gait_state
        if st is None:
            return {"planted": [], "planned": [], "swing": None}
        planted = []
        for side, T in (("left", st.T_world_left_foot), ("right", st.T_world_right_foot)):
            if st.stance in ("double", side):
                planted.append((side, tuple(float(x) for x in T[:3, 3]), float(math.atan2(T[1, 0], T[0, 0]))))
        planned = [(side, tuple(float(x) for x in p)) for side, p in st.footholds]
        swing = None if st.stance == "double" else ("right" if st.stance == "left" else "left")
        return {"planted": planted, "planned": planned, "swing": swing}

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
        self._gait_count += 1
        gait_step = self._gait_count >= self.sonic_config.gait_every or self._gait_reset_pending
        if gait_step:
            self._gait_count = 0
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
        world.data.ctrl[self._act_ix] = self._servo_targets(world, t, period)
        if not gait_step:
            return
        self._monitor_count += 1
        if self._monitor_count >= self.sonic_config.feasibility_every and self.gait_state is not None:
            self._monitor_count = 0
            st = self.gait_state
            was_fallen = self.monitor.fell
            self.feasibility_state = self.monitor.update(st.t_s, st.T_world_pelvis, world.data.qpos[self._q_ix], st.planted_feet())
            if self.monitor.fell and not was_fallen:
                log.warning("fall at t = %.3f s: the ZMP left the support polygon for %.3f s", t,
                            self.feasibility_state.outside_s)  # fmt: skip

    def _write_base_and_legs(self, world) -> None:
        """The gait's pelvis pose and leg joints for SONIC's root reference, with their finite-difference rates."""
        t = world.t_s
        ref = BaseReference(p_world_xy=np.array(self._p_xy, dtype=float), yaw_rad=float(self._yaw),
                            height_m=float(self._height), v_world_xy=np.array(self._v_xy, dtype=float),
                            yaw_rate_radps=float(self._yaw_rate))  # fmt: skip
        q_now = world.data.qpos[self._q_ix]  # a view: the gait copies it
        if self._gait_reset_pending:
            self.gait.reset(ref, t)
            self._gait_reset_pending = False
            self._prev_pose = None
        st = self.gait.update(t, ref, q_joints=q_now)
        T = st.T_world_pelvis
        v, omega_body, dq_legs = np.zeros(3), np.zeros(3), np.zeros(12)
        if self._prev_pose is not None and t > self._prev_pose[0]:
            t0, T0, q0 = self._prev_pose
            dt = t - t0
            v = (T[:3, 3] - T0[:3, 3]) / dt
            omega_body = _rotation_vector(T0[:3, :3].T.dot(T[:3, :3])) / dt
            dq_legs = (st.q_legs - q0) / dt
        self._prev_pose = (t, T.copy(), st.q_legs.copy())
        self.gait_state = st
        world.set_base_state(T[:3, 3], np.array(_quat_wxyz(T[:3, :3])), v, omega_body)
        world.data.qpos[self._leg_qpos_ix] = st.q_legs
        world.data.qvel[self._leg_qvel_ix] = dq_legs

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


def _quat_wxyz(R: np.ndarray) -> tuple[float, float, float, float]:
    """pipeline.frames.matrix_to_quat_wxyz (Shepperd's method, w >= 0) on floats: the executor calls it at 500 Hz."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    tr = r00 + r11 + r22
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    w, x, y, z = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    return (w, x, y, z) if w >= 0 else (-w, -x, -y, -z)


def _rotation_vector(R: np.ndarray) -> np.ndarray:
    """pipeline.frames.so3_log on floats: axis times angle (3,) [rad] from the unit quaternion (w >= 0)."""
    w, x, y, z = _quat_wxyz(R)
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return np.array([2.0 * x, 2.0 * y, 2.0 * z])
    k = 2.0 * math.atan2(s, w) / s
    return np.array([k * x, k * y, k * z])

