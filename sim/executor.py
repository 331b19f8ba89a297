"""Whole-body executor: the IDEAL stand-in for SONIC (``--executor ideal``, an upper bound) that realises `planner` messages in MuJoCo.

The SONIC-faithful executor (the default, ``--executor sonic``) is sim.sonic_executor.SonicExecutor,
which reuses this class's upper-body IK and servo-target code.

This is not SONIC. SONIC is a learned whole-body tracking policy whose weights cannot be used
here; this executor consumes exactly the PlannerMessage SONIC's deploy consumes (decoded from
the bridge's bytes with pipeline.sonic.protocol) and realises it with simple, documented means:

- Base (what SONIC's balance and locomotion would do): driven kinematically. The pelvis
  follows ``movement``/``speed`` inside the mode's speed band (IDLE 0, SLOW_WALK 0.1-0.8,
  WALK 0.8-2.5, RUN 2.5-7.5 m/s) under an acceleration limit, turns towards ``facing`` under
  a yaw-rate limit, and moves to ``height`` (-1: SONIC's 0.78874 m) at a limited rate. The
  legs hold a nominal stance (knees bend to lower the pelvis). Nothing balances: the base pose
  is written into the free joint every physics step.
- Upper body: the waist and both arms track the three VR points through Pinocchio IK
  (pipeline.kinematics.g1.G1Kinematics) at ``ik_rate_hz``; torque-limited PD servos with
  gravity compensation (sim.scene) make the arm physically simulated, so racket-ball contact is
  real MuJoCo contact. Between IK solutions the joint reference is a second-order hold
  (position, velocity and acceleration from the last three solutions), and the servos get a
  computed-torque feed-forward tau_ff = M(q) qdd_ref + c(q, qd) - g_comp (MuJoCo's own mass
  matrix and bias forces of the last step, so the 0.3 kg racket is included) folded into the
  position target; the actuators clip the total to the G1's torque limits.
- Latency: every message takes effect ``command_latency_s`` after it is received; with no
  message for ``command_timeout_s`` the executor drops to IDLE with the ready arm posture, as
  the deploy does after 1 s.
- State out (``g1_debug_state``): what SONIC's deploy publishes, measured by the robot's sensors (sim.sensors:
  the pelvis IMU's attitude and rate, the joint encoders), never the world's pelvis position. The legs of this
  stand-in slide (``plants_feet`` False), so leg odometry cannot follow it: in-process users (sim.evaluation,
  the console's SimBackend) hand the pipeline the true poses for it, as befits the upper bound.

To run real SONIC sim-to-sim instead (needs the GEAR-SONIC weights): start SONIC's MuJoCo loop
``python gear_sonic/scripts/run_sim_loop.py`` and its deploy ``deploy.sh sim --input-type
zmq_manager`` from NVlabs/GR00T-WholeBodyControl; our bridge then publishes to it on :5556
unchanged (see docs/SONIC_INTERFACE.md).
"""
from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, field

import mujoco
import numpy as np

from pipeline.frames import invert_transform, make_transform, matrix_to_quat_wxyz, quat_wxyz_to_matrix, rot_z, wrap_angle, yaw_of_matrix
from pipeline.kinematics.g1 import WAIST_JOINT_NAMES, G1Kinematics, IkConfig, arm_joint_names
from pipeline.planning.command import LocomotionMode
from pipeline.planning.intercept import CONTACT_ARM_POSTURE
from pipeline.sonic.protocol import PlannerMessage, decode_planner
from sim.scene import UPPER_BODY_JOINTS
from sim.sensors import G1Sensors, SensorConfig

log = logging.getLogger(__name__)

SONIC_DEFAULT_HEIGHT_M = 0.78874
MODEL_STANDING_HEIGHT_M = 0.793  # pelvis height of Unitree's G1 with straight legs
SPEED_BANDS_MPS = {
    LocomotionMode.IDLE: (0.0, 0.0),
    LocomotionMode.SLOW_WALK: (0.1, 0.8),
    LocomotionMode.WALK: (0.8, 2.5),
    LocomotionMode.RUN: (2.5, 7.5),
}
DEFAULT_SPEED_MPS = {LocomotionMode.IDLE: 0.0, LocomotionMode.SLOW_WALK: 0.4, LocomotionMode.WALK: 1.5, LocomotionMode.RUN: 3.5}


@dataclass(frozen=True, kw_only=True)
class ExecutorConfig:
    """Stand-in dynamics of SONIC's realisation of a planner command.

    command_latency_s: delay from message receipt to effect [s] (SONIC: 10 Hz planner, 50 Hz policy)
    command_timeout_s: no message for this long -> IDLE [s] (the deploy's 1 s)
    max_accel_mps2: planar acceleration limit of the pelvis [m/s^2] (a humanoid sprint start reaches 3-5)
    max_yaw_rate_radps: turning rate limit [rad/s]
    height_rate_mps: vertical speed limit of the pelvis [m/s]
    min_height_m: lowest pelvis height the stance allows [m]
    thigh_length_m, shank_length_m: leg lengths used to bend the knees for a lower pelvis [m]
    ik_rate_hz: upper-body IK rate [Hz] (SONIC's policy runs at 50 Hz)
    ik: IK settings (warm-started every tick, so few iterations suffice)
    torque_feedforward: add the inverse-dynamics torque of the joint reference to the servos [-]; off by
        default: it tracks a smooth joint reference 4x closer (tests/test_executor.py), but the closed loop's
        reference comes from 50 Hz IK whose second differences are noisy (40 standard trials, seed 0:
        hit 50 % without, 32.5 % with)
    arm_hold_position_m, arm_hold_rotation_rad: the right arm keeps its last IK solution while its wrist target,
        expressed in the torso frame, stays this close to the target of that solution [m, rad]: a stroke that
        turns the contact pose about the waist (pipeline.planning.targets) is then realised by the waist alone
        with the arm rigid, so the racket runs along a known arc and the arm IK cannot wander between branches
    arm_ik: IK settings of a right-arm re-solve (warm-started and, when that lands far from the target, also
        seeded from the forehand contact posture; the solution nearer the target wins)
    arm_reseed_cost: a warm-started right-arm solution with position error + rotation_weight * rotation error
        above this is retried from the forehand contact posture [m]
    max_ref_accel_radps2: clip of the reference joint acceleration (finite differences of IK) [rad/s^2]
    max_ref_speed_radps: the joint reference moves at most this fast (a jump of the IK solution, e.g. to
        another branch, becomes a ramp the torque-limited servos can follow) [rad/s]
    """

    command_latency_s: float = 0.04
    command_timeout_s: float = 1.0
    max_accel_mps2: float = 5.0
    max_yaw_rate_radps: float = 3.0
    height_rate_mps: float = 0.5
    min_height_m: float = 0.55
    thigh_length_m: float = 0.30
    shank_length_m: float = 0.30
    ik_rate_hz: float = 50.0
    ik: IkConfig = field(default_factory=lambda: IkConfig(max_iterations=12, max_step_rad=0.4))
    torque_feedforward: bool = False
    max_ref_accel_radps2: float = 400.0
    max_ref_speed_radps: float = 15.0
    arm_hold_position_m: float = 0.01
    arm_hold_rotation_rad: float = 0.03
    arm_ik: IkConfig = field(default_factory=lambda: IkConfig(max_iterations=15, max_step_rad=0.4, rotation_weight=0.5))
    arm_reseed_cost: float = 0.03


def contiguous(index: np.ndarray) -> slice | np.ndarray:
    """A slice selecting the same elements as an integer index array when they are consecutive and increasing,
    else the array itself."""
    idx = np.asarray(index, dtype=int).reshape(-1)
    if len(idx) > 0 and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx


def planar_velocity_command(msg: PlannerMessage) -> np.ndarray:
    """Desired planar velocity (2,) [m/s]: movement direction times the speed clipped to the mode's band."""
    try:
        mode = LocomotionMode(msg.mode)
    except ValueError:
        return np.zeros(2)  # squat/kneel/styled modes: the stand-in stands still
    if mode == LocomotionMode.IDLE:
        return np.zeros(2)
    direction = np.asarray(msg.movement[:2], dtype=float)
    norm = float(np.linalg.norm(direction))
    if not np.isfinite(norm) or norm < 1e-6:
        return np.zeros(2)
    lo, hi = SPEED_BANDS_MPS[mode]
    speed = DEFAULT_SPEED_MPS[mode] if msg.speed < 0 else float(np.clip(msg.speed, lo, hi))
    return direction / norm * speed


class WholeBodyExecutor:
    """Realises decoded SONIC planner messages on a SimWorld; use ``pre_step`` as the world's controller.

    This is the ``ideal`` executor: it realises the planner's own model (speed bands up to 7.5 m/s, 5 m/s^2,
    40 ms, stiff arm servos), an upper bound of what the pipeline can do; ``sonic`` (sim.sonic_executor) is
    the default.
    """

    kind = "ideal"
    plants_feet = False  # the legs hold a squat and slide: leg odometry over planted feet does not apply

    def __init__(self, world, config: ExecutorConfig | None = None, kinematics: G1Kinematics | None = None,
                 sensors: SensorConfig | None = None) -> None:  # fmt: skip
        self.config = config or ExecutorConfig()
        self.sensors = G1Sensors(sensors)
        self.world = world
        self.kin = kinematics or G1Kinematics.from_mjcf(world.info.g1_path)
        if tuple(self.kin.joint_names) != tuple(world.joint_names):
            raise ValueError("Pinocchio and MuJoCo joint orders differ; both must be the G1's MuJoCo order")
        self._upper = np.array([world.joint_names.index(n) for n in UPPER_BODY_JOINTS])
        self._act = np.array([world.model.actuator(f"{n.removesuffix('_joint')}").id for n in UPPER_BODY_JOINTS])
        kp = world.model.actuator_gainprm[self._act, 0]
        kv = -world.model.actuator_biasprm[self._act, 2]
        self._kv_over_kp = kv / kp
        self._kp = kp
        self._dadr_upper = np.asarray(world.joint_dadr[self._upper])
        self._qacc_scratch = np.zeros(world.model.nv)
        self._Mqdd = np.zeros(world.model.nv)
        # The same index sets as slices where they are contiguous (they are in Unitree's MJCF): the servo targets run
        # at 1 kHz, and a basic slice costs a fraction of a fancy index.
        self._up_ix = contiguous(self._upper)
        self._dadr_up_ix = contiguous(self._dadr_upper)
        self._act_ix = contiguous(self._act)
        self._right = np.array([self.kin.joint_index(n) for n in arm_joint_names("right")])
        self._left = np.array([self.kin.joint_index(n) for n in arm_joint_names("left")])
        self._waist = np.array([self.kin.joint_index(n) for n in WAIST_JOINT_NAMES])
        self._legs = np.array([i for i, n in enumerate(world.joint_names) if "hip" in n or "knee" in n or "ankle" in n])
        leg_names = [world.joint_names[i] for i in self._legs]
        self._squat_pattern = np.array([-1.0 if "hip_pitch" in n or "ankle_pitch" in n else (2.0 if "knee" in n else 0.0)
                                        for n in leg_names])  # fmt: skip
        self._legs_qpos_ix = contiguous(world.joint_qadr[self._legs])
        self._legs_qvel_ix = contiguous(world.joint_dadr[self._legs])
        self._q_contact_seed = self.kin.q_from_named(CONTACT_ARM_POSTURE)[self._right]
        self._pending: deque[tuple[float, PlannerMessage]] = deque()
        self.reset()

    # --- lifecycle ---------------------------------------------------------------------
    def reset(self, p_world_base_xy: np.ndarray | None = None, yaw_rad: float = 0.0) -> None:
        """Stand in the ready posture at a planar position and heading; forget all commands. The sensors restart
        (a new session: the IMU's bias and heading zero are drawn again)."""
        self.sensors.reset()
        self._pending.clear()
        self.active: PlannerMessage | None = None
        self._last_receipt_s = -math.inf
        self._p_xy = np.zeros(2) if p_world_base_xy is None else np.asarray(p_world_base_xy, dtype=float).copy()
        self._v_xy = np.zeros(2)
        self._yaw = float(yaw_rad)
        self._yaw_rate = 0.0
        self._height = SONIC_DEFAULT_HEIGHT_M
        self._vz = 0.0
        q = self._rest_q()
        self.q_target = q.copy()  # (29,) IK solution, MuJoCo order
        self._dq_target = np.zeros_like(q)
        self._ddq_target = np.zeros_like(q)
        self._next_ik_s = -math.inf
        self._t_ik_s = 0.0
        self._arm_anchor: np.ndarray | None = None  # torso-frame wrist target (4, 4) of the held arm solution
        self._arm_q_hold = q[self._right].copy()
        w = self.world
        w.data.qpos[w.joint_qadr] = q
        w.data.qvel[w.joint_dadr] = 0.0
        self._write_base_and_legs(w)
        w.data.ctrl[self._act] = q[self._upper]
        mujoco.mj_forward(w.model, w.data)

    def _rest_q(self) -> np.ndarray:
        """The posture with no VR target (29,); the sonic executor has its own (sim.sonic_kinematics)."""
        return self.kin.ready_q()

    def receive(self, data: bytes, t_s: float) -> PlannerMessage:
        """Decode a `planner` message's bytes (as the deploy does) and queue it behind the latency."""
        msg = decode_planner(data)
        self.receive_message(msg, t_s)
        return msg

    def receive_message(self, msg: PlannerMessage, t_s: float) -> None:
        self._pending.append((t_s + self.config.command_latency_s, msg))
        self._last_receipt_s = t_s

    # --- per physics step ---------------------------------------------------------------
    def pre_step(self, world) -> None:
        """Advance the command state by one physics step and write base, legs and servo targets."""
        t, dt = world.t_s, world.timestep_s
        while self._pending and self._pending[0][0] <= t + 1e-12:
            self.active = self._pending.popleft()[1]
        if self.active is not None and t - self._last_receipt_s > self.config.command_timeout_s + self.config.command_latency_s:
            log.info("no planner message for %.2f s: IDLE", t - self._last_receipt_s)
            self.active = None
        self._advance_base(dt)
        self._write_base_and_legs(world)
        period = 1.0 / self.config.ik_rate_hz
        if t >= self._next_ik_s:
            self._next_ik_s = t + period - 1e-9
            q_new = self._solve_upper_body()
            step = self.config.max_ref_speed_radps * period
            q_new = self.q_target + np.clip(q_new - self.q_target, -step, step)
            dq_new = (q_new - self.q_target) / period
            a_max = self.config.max_ref_accel_radps2
            self._ddq_target = np.clip((dq_new - self._dq_target) / period, -a_max, a_max)
            self._dq_target = dq_new
            self.q_target = q_new
            self._t_ik_s = t
        world.data.ctrl[self._act_ix] = self._servo_targets(world, t, period)

    def _servo_targets(self, world, t: float, period: float) -> np.ndarray:
        """Position targets of the upper-body servos: second-order hold of the IK reference, the
        velocity feed-forward of the PD (kv/kp dq_ref) and the computed torque over kp.

        A position servo applies kp (ctrl - q) - kv qd, so ctrl = q_ref + kv/kp qd_ref + tau_ff/kp
        gives kp (q_ref - q) + kv (qd_ref - qd) + tau_ff.
        """
        up = self._up_ix
        hold = min(max(t - self._t_ik_s, 0.0), period)
        ddq = self._ddq_target[up]
        dq_target = self._dq_target[up]
        dq_ref = dq_target + hold * ddq
        q_ref = self.q_target[up] + hold * dq_target + 0.5 * hold * hold * ddq
        ctrl = q_ref + self._kv_over_kp * dq_ref
        if self.config.torque_feedforward:
            d = world.data
            da = self._dadr_up_ix
            self._qacc_scratch[da] = ddq  # the other entries stay zero
            mujoco.mj_mulM(world.model, d, self._Mqdd, self._qacc_scratch)
            # qfrc_bias holds Coriolis, centrifugal and gravity; the servos' gravity compensation
            # (actgravcomp) already supplies qfrc_gravcomp, the racket's weight is left to the feed-forward.
            tau = self._Mqdd[da] + d.qfrc_bias[da] - d.qfrc_gravcomp[da]
            ctrl = ctrl + tau / self._kp
        return ctrl

    def _advance_base(self, dt: float) -> None:
        """The stand-in's base: velocity towards the command at a bounded acceleration, heading rate and height rate
        clipped (scalar math: this runs at every physics step)."""
        cfg, msg = self.config, self.active
        v_des = (0.0, 0.0) if msg is None else planar_velocity_command(msg)
        vx, vy = float(self._v_xy[0]), float(self._v_xy[1])
        dvx, dvy = float(v_des[0]) - vx, float(v_des[1]) - vy
        n = math.sqrt(dvx * dvx + dvy * dvy)
        if n > cfg.max_accel_mps2 * dt:
            f = cfg.max_accel_mps2 * dt / n
            dvx, dvy = dvx * f, dvy * f
        nx, ny = vx + dvx, vy + dvy
        self._p_xy = np.array([float(self._p_xy[0]) + 0.5 * (vx + nx) * dt, float(self._p_xy[1]) + 0.5 * (vy + ny) * dt])
        self._v_xy = np.array([nx, ny])
        fx, fy = (math.nan, math.nan) if msg is None else (float(msg.facing[0]), float(msg.facing[1]))
        if msg is not None and math.isfinite(fx) and math.isfinite(fy) and math.sqrt(fx * fx + fy * fy) > 1e-6:
            err = wrap_angle(math.atan2(fy, fx) - self._yaw)
            rate = min(max(err / max(dt, 1e-9), -cfg.max_yaw_rate_radps), cfg.max_yaw_rate_radps)
        else:
            rate = 0.0
        self._yaw_rate = rate
        self._yaw = wrap_angle(self._yaw + rate * dt)
        h_des = SONIC_DEFAULT_HEIGHT_M if msg is None or msg.height < 0 or not math.isfinite(msg.height) else float(msg.height)
        h_des = min(max(h_des, cfg.min_height_m), MODEL_STANDING_HEIGHT_M)
        vz = min(max((h_des - self._height) / max(dt, 1e-9), -cfg.height_rate_mps), cfg.height_rate_mps)
        self._vz = vz
        self._height += vz * dt

    def _write_base_and_legs(self, world) -> None:
        quat = matrix_to_quat_wxyz(rot_z(self._yaw))
        world.set_base_state(np.array([self._p_xy[0], self._p_xy[1], self._height]), quat,
                             np.array([self._v_xy[0], self._v_xy[1], self._vz]), np.array([0.0, 0.0, self._yaw_rate]))  # fmt: skip
        # Symmetric squat: hip pitch -a, knee 2a, ankle pitch -a lowers the pelvis by 2 L (1 - cos a).
        drop = MODEL_STANDING_HEIGHT_M - self._height
        L = 0.5 * (self.config.thigh_length_m + self.config.shank_length_m)
        a = math.acos(min(max(1.0 - drop / (2.0 * L), -1.0), 1.0))
        world.data.qpos[self._legs_qpos_ix] = self._squat_pattern * a  # -a, 2a or 0 per joint (a >= 0)
        world.data.qvel[self._legs_qvel_ix] = 0.0

    def _solve_upper_body(self) -> np.ndarray:
        """IK for the three VR points of the active message (ready posture when there is none)."""
        msg = self.active
        if msg is None or not msg.has_vr:
            if msg is None:
                self._arm_anchor = None
                return self._rest_q()
            return self.q_target.copy()
        pos = np.asarray(msg.vr_position, dtype=float).reshape(3, 3)
        quats = (np.asarray(msg.vr_orientation, dtype=float).reshape(3, 4) if msg.vr_orientation is not None
                 else np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)))  # fmt: skip
        if not (np.isfinite(pos).all() and np.isfinite(quats).all()):
            return self.q_target.copy()
        targets = [make_transform(quat_wxyz_to_matrix(quats[i]), pos[i]) for i in range(3)]
        return self._solve_vr_targets(targets)

    def _solve_vr_targets(self, targets: list[np.ndarray]) -> np.ndarray:
        """Joints (29,) for the VR points' pelvis-frame targets (4, 4) [left wrist, right wrist, head]: the waist to
        the head point, the right arm (held while its target is fixed to the torso), the left arm."""
        q = self.q_target.copy()
        q = self._solve_waist(q, targets[2])
        q = self._solve_right_arm(q, targets[1])
        return self.kin.solve_arm_ik("left", targets[0], q, config=self.config.ik).q_joints

    def _solve_right_arm(self, q: np.ndarray, T_pelvis_target: np.ndarray) -> np.ndarray:
        """Right arm joints for a wrist target, given the waist already in ``q``: held while the target is
        (nearly) fixed to the torso, otherwise re-solved (warm start, and the contact posture as a second seed)."""
        cfg = self.config
        T_torso_target = invert_transform(self.kin.frame_pose(q, "torso_link")) @ T_pelvis_target
        if self._arm_anchor is not None:
            dp = float(np.linalg.norm(T_torso_target[:3, 3] - self._arm_anchor[:3, 3]))
            dr = float(np.linalg.norm(_rotation_log(self._arm_anchor[:3, :3].T @ T_torso_target[:3, :3])))
            if dp < cfg.arm_hold_position_m and dr < cfg.arm_hold_rotation_rad:
                q = q.copy()
                q[self._right] = self._arm_q_hold
                return q
        w = cfg.arm_ik.rotation_weight
        best = self.kin.solve_arm_ik("right", T_pelvis_target, q, config=cfg.arm_ik)
        best_cost = best.position_error_m + w * best.rotation_error_rad
        if best_cost > cfg.arm_reseed_cost:
            seed = q.copy()
            seed[self._right] = self._q_contact_seed
            alt = self.kin.solve_arm_ik("right", T_pelvis_target, seed, config=cfg.arm_ik)
            alt_cost = alt.position_error_m + w * alt.rotation_error_rad
            if alt_cost < best_cost - 0.01:  # a branch change must buy a clearly better pose
                best, best_cost = alt, alt_cost
        self._arm_anchor = T_torso_target
        self._arm_q_hold = best.q_joints[self._right].copy()
        return best.q_joints

    def _solve_waist(self, q: np.ndarray, T_pelvis_head: np.ndarray, iterations: int = 4) -> np.ndarray:
        """Damped least squares of the waist on the head point's orientation and position."""
        q = q.copy()
        for _ in range(iterations):
            T = self.kin.frame_pose(q, "sonic_head")
            R_err = T_pelvis_head[:3, :3] @ T[:3, :3].T
            angle_axis = _rotation_log(R_err)
            e = np.concatenate([T_pelvis_head[:3, 3] - T[:3, 3], angle_axis])
            J = self.kin.frame_jacobian(q, "sonic_head")[:, self._waist]  # (6, 3)
            dq = J.T @ np.linalg.solve(J @ J.T + 0.05**2 * np.eye(6), e)
            q[self._waist] = np.clip(q[self._waist] + dq, self.kin.q_lower[self._waist], self.kin.q_upper[self._waist])
        return q

    # --- state out -----------------------------------------------------------------------
    def base_heading_rad(self) -> float:
        return self._yaw

    def g1_debug_state(self) -> dict:
        """The g1_debug map SONIC's deploy publishes (the keys our pipeline reads, MuJoCo joint order), as the
        robot's sensors measure it (sim.sensors): IMU attitude and rate, encoder joints; no world position."""
        w = self.world
        T = w.base_pose()
        _, omega_body = w.base_velocity()
        imu, body_q, body_dq = self.sensors.sample(w.t_s, T[:3, :3], omega_body, w.joint_q(), w.joint_dq())
        R_meas = quat_wxyz_to_matrix(imu.base_quat)
        # The torso's attitude as the robot computes it: the IMU's error carried through the waist.
        R_torso = R_meas @ T[:3, :3].T @ w.body_pose(w.torso_body_id)[:3, :3]
        msg = self.active
        return {
            "base_quat": imu.base_quat.tolist(),
            "base_ang_vel": imu.base_ang_vel.tolist(),
            "body_torso_quat": matrix_to_quat_wxyz(R_torso).tolist(),
            "body_torso_ang_vel": w.data.cvel[w.torso_body_id, :3].tolist(),
            "body_q": body_q.tolist(),
            "body_dq": body_dq.tolist(),
            "body_q_target": self.q_target.tolist(),
            "last_action": self.q_target.tolist(),
            "base_trans_target": [float(self._p_xy[0]), float(self._p_xy[1]), float(self._height)],
            "base_quat_target": matrix_to_quat_wxyz(rot_z(self._yaw)).tolist(),
            "delta_heading": float(yaw_of_matrix(R_meas)),
            "vr_3point_position": [] if msg is None or msg.vr_position is None else [float(x) for x in msg.vr_position],
            "vr_3point_orientation": [] if msg is None or msg.vr_orientation is None else [float(x) for x in msg.vr_orientation],
            "vr_3point_compliance": [] if msg is None or msg.vr_compliance is None else [float(x) for x in msg.vr_compliance],
            "sim_time_s": w.t_s,
        }


def _rotation_log(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector (3,) of a rotation matrix."""
    cos = float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    angle = math.acos(cos)
    if angle < 1e-9:
        return np.zeros(3)
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2.0 * math.sin(angle))
    return axis * angle
