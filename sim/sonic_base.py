"""SONIC-like base response: 10 Hz kinematic replanning, look-ahead, cross-fade, a critically damped root spring, G1 envelope.

Pure numpy (no MuJoCo): :class:`SonicBase` turns the stream of decoded `planner` messages into the
pelvis's planar position, velocity, heading and height over time, the way SONIC's deploy and its
kinematic planner do (NVlabs/GR00T-WholeBodyControl; files and lines cited on each parameter):

1. A planner thread ticks at 10 Hz with an unknown phase to our messages. At each tick it reads the
   latest message and replans when SONIC's replan logic says so: mode, facing or height changed
   (always), or, in a moving mode, speed or direction changed or the periodic timer expired.
2. The new plan reaches the control loop a fraction of a 50 Hz control tick later (timing jitter),
   starts ``look_ahead_frames`` control frames ahead of the playing motion, from that motion's state,
   and is cross-faded in over ``blend_frames`` control frames.
3. Each plan's root follows a critically damped spring (SONIC's planner spring, halflife
   ``position_halflife_s``): the root position tracks a target that moves at the commanded velocity,
   starting on the root, so from velocity v0 towards the command v_c
       v(t) = v_c + (v0 - v_c) (1 - y t) exp(-y t),   y = 2 ln 2 / halflife
   (it overshoots the command by exp(-2) = 13.5 % at t = 2 / y and settles on it). The heading
   follows SONIC's heading spring (halflife ``heading_halflife_s``) towards the facing direction.
4. What the G1 realises is that motion inside its envelope: a speed cap, a body-frame acceleration
   envelope (forward / backward / sideways), a yaw-rate and a yaw-acceleration limit.

The cross-fade blends the root *velocity* and yaw rate (SONIC blends positions; blending velocities
keeps the root's velocity continuous, which a body with mass has to be).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.frames import wrap_angle
from pipeline.sonic.protocol import PlannerMessage

SONIC_DEFAULT_HEIGHT_M = 0.78874  # SONIC's standing pelvis height (docs/SONIC_INTERFACE.md)
IDLE, SLOW_WALK, WALK, RUN, SQUAT, KNEEL_TWO_LEG, KNEEL_ONE_LEG = 0, 1, 2, 3, 4, 5, 6
MOVING_MODES = (SLOW_WALK, WALK, RUN)
HEIGHT_MODES = {SQUAT: (0.4, 0.8), KNEEL_TWO_LEG: (0.2, 0.4), KNEEL_ONE_LEG: (0.2, 0.4)}  # planner_onnx.md mode table


class SonicBaseError(ValueError):
    """Invalid base-response parameters."""


@dataclass(frozen=True, kw_only=True)
class SonicBaseConfig:
    """Parameters of the SONIC-like base response; each default says where it comes from.

    planner_period_s: planner thread period [s], 0.1: ``planner_dt_(0.1)`` (g1_deploy_onnx_ref.cpp:2166,
        planner_onnx.md "dedicated thread at 10 Hz")
    control_period_s: control loop period [s], 0.02: the 50 Hz control loop (planner_onnx.md, Threading Model)
    look_ahead_frames: a new plan starts this many control frames ahead of the playing one, 2:
        ``motion_look_ahead_steps`` (planner_onnx.md, Context Construction)
    blend_frames: cross-fade length in control frames, 8: ``blend_num_frames = 8`` (g1_deploy_onnx_ref.cpp:3214)
    position_halflife_s: halflife of the root spring [s] (0.1-2), 0.8: ``y = (4 ln2) / (0.8 + eps) / 2``
        (motionbricks/.../demo/full_agent.py:246, the kinematic planner's spring model)
    heading_halflife_s: halflife of the heading spring [s] (0.05-1), 0.17 (full_agent.py:279)
    replan_interval_s: periodic replan in moving modes other than RUN [s], 1.0: ``replan_interval_``
        (g1_deploy_onnx_ref.cpp:231)
    replan_interval_run_s: periodic replan while running [s], 0.1: ``replan_interval_running_`` (:228)
    slow_walk_band_mps, walk_band_mps, run_band_mps: commanded-speed clamps per mode [m/s]: SONIC's gamepad
        clamps slow walk to 0.2-0.8, walk to 0.8-1.5 and run to 1.5-3.0 (gamepad.hpp:354-366); a speed
        <= 0 (mode default) becomes the band's lower end, as the gamepad's clamp of -1 does
    max_speed_mps: overall planar speed cap [m/s], 2.0: Unitree quotes about 2 m/s for the G1
        (docs REFERENCE_NUMBERS.md)
    max_accel_forward_mps2: forward acceleration limit in the pelvis frame [m/s^2], 2.5; max_accel_backward_mps2,
        max_accel_lateral_mps2: backwards and sideways [m/s^2], 1.5: the envelope issue #15 sets for a G1
        (with 2.0 m/s and 150 ms of extra lag it gave the paper's 75 % hit); calibrate against a real G1
    max_yaw_rate_radps: turning-rate limit [rad/s], 2.0: SONIC's gamepad turns the facing by at most 0.02 rad
        per input tick (gamepad.hpp:388) at the 100 Hz input rate (planner_onnx.md, Threading Model)
    max_yaw_accel_radps2: yaw-acceleration limit [rad/s^2], 16.3: the heading spring's rate constant
        (2 ln 2 / 0.17 s = 8.15 1/s) times the 2 rad/s rate limit, i.e. the limit is reached in one
        heading-spring time constant
    pickup_jitter_s: a new plan reaches the control loop uniformly 0-this late [s], 0.02: the control thread
        picks the planner's output up on its next 50 Hz tick (planner_onnx.md, Threading Model step 4)
    pickup_delay_s: a fixed extra delay of every plan [s], 0: none in SONIC's deploy; a calibration against a real G1
        may find one (a network hop, inference time)
    height_halflife_s: halflife of the pelvis-height spring in squat/kneel modes [s], 0.8 (the root spring's)
    command_timeout_s: no message for this long -> IDLE [s], 1.0 (the deploy's timeout, docs/SONIC_INTERFACE.md)
    planner_phase_s: first planner tick after a reset [s] in [0, planner_period_s); None: drawn from the seed
        (the deploy's planner thread runs on its own clock)
    seed: seed of the planner-thread phase and the pickup jitter
    """

    planner_period_s: float = 0.1
    control_period_s: float = 0.02
    look_ahead_frames: int = 2
    blend_frames: int = 8
    position_halflife_s: float = 0.8
    heading_halflife_s: float = 0.17
    replan_interval_s: float = 1.0
    replan_interval_run_s: float = 0.1
    slow_walk_band_mps: tuple[float, float] = (0.2, 0.8)
    walk_band_mps: tuple[float, float] = (0.8, 1.5)
    run_band_mps: tuple[float, float] = (1.5, 3.0)
    max_speed_mps: float = 2.0
    max_accel_forward_mps2: float = 2.5
    max_accel_backward_mps2: float = 1.5
    max_accel_lateral_mps2: float = 1.5
    max_yaw_rate_radps: float = 2.0
    max_yaw_accel_radps2: float = 16.3
    pickup_jitter_s: float = 0.02
    pickup_delay_s: float = 0.0
    height_halflife_s: float = 0.8
    command_timeout_s: float = 1.0
    planner_phase_s: float | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        positive = ("planner_period_s", "control_period_s", "position_halflife_s", "heading_halflife_s", "max_speed_mps",
                    "max_accel_forward_mps2", "max_accel_backward_mps2", "max_accel_lateral_mps2", "max_yaw_rate_radps",
                    "max_yaw_accel_radps2", "height_halflife_s", "replan_interval_s", "replan_interval_run_s")  # fmt: skip
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise SonicBaseError(f"{name} must be finite and > 0, got {value!r}")
        if self.planner_phase_s is not None and not 0 <= self.planner_phase_s < self.planner_period_s:
            raise SonicBaseError(f"planner_phase_s must be in [0, {self.planner_period_s}), got {self.planner_phase_s!r}")
        if self.look_ahead_frames < 0 or self.blend_frames < 1 or not self.pickup_jitter_s >= 0 or not self.pickup_delay_s >= 0:
            raise SonicBaseError("look_ahead_frames must be >= 0, blend_frames >= 1, pickup_jitter_s and pickup_delay_s >= 0")
        for name in ("slow_walk_band_mps", "walk_band_mps", "run_band_mps"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise SonicBaseError(f"{name} must be (lo, hi) with 0 <= lo <= hi, got {(lo, hi)!r}")

    def band(self, mode: int) -> tuple[float, float]:
        """Speed band (lo, hi) [m/s] of a moving mode."""
        return {SLOW_WALK: self.slow_walk_band_mps, WALK: self.walk_band_mps, RUN: self.run_band_mps}[mode]


def spring_rate(halflife_s: float) -> float:
    """SONIC's spring rate y [1/s] of a halflife: y = (4 ln 2 / halflife) / 2 (full_agent.py:246)."""
    return 2.0 * math.log(2.0) / halflife_s


def commanded_velocity(msg: PlannerMessage | None, config: SonicBaseConfig) -> np.ndarray:
    """Planar velocity (2,) [m/s] a message asks of the planner: direction times the band-clamped, capped speed."""
    if msg is None or msg.mode not in MOVING_MODES:
        return np.zeros(2)
    direction = np.asarray(msg.movement[:2], dtype=float)
    norm = float(np.linalg.norm(direction))
    if not math.isfinite(norm) or norm < 1e-5:  # SONIC turns in place below 1e-5 (planner_onnx.md)
        return np.zeros(2)
    lo, hi = config.band(msg.mode)
    speed = lo if not (math.isfinite(msg.speed) and msg.speed > 0) else float(np.clip(msg.speed, lo, hi))
    return direction / norm * min(speed, config.max_speed_mps)


def target_heading(msg: PlannerMessage | None, fallback_rad: float) -> float:
    """Facing angle [rad] of a message, or the fallback when it has none."""
    if msg is None or not np.all(np.isfinite(msg.facing[:2])) or np.linalg.norm(msg.facing[:2]) < 1e-9:
        return fallback_rad
    return math.atan2(msg.facing[1], msg.facing[0])


def target_height(msg: PlannerMessage | None) -> float:
    """Pelvis height [m] SONIC's planner goes to: ``height`` only in squat/kneel modes, the clip's otherwise."""
    if msg is None or msg.mode not in HEIGHT_MODES or not (math.isfinite(msg.height) and msg.height >= 0):
        return SONIC_DEFAULT_HEIGHT_M
    lo, hi = HEIGHT_MODES[msg.mode]
    return float(np.clip(msg.height, lo, hi))


@dataclass(frozen=True)
class Plan:
    """One planner output from t0_s: root velocity and heading springs from (v0, yaw0, yaw_rate0)."""

    t0_s: float
    v0: tuple[float, float]  # [m/s]
    v_cmd: tuple[float, float]  # [m/s]
    yaw0_rad: float
    yaw_rate0_radps: float
    yaw_target_rad: float
    y_pos: float
    y_yaw: float

    def velocity(self, t_s: float) -> tuple[float, float]:
        s = max(t_s - self.t0_s, 0.0)
        k = (1.0 - self.y_pos * s) * math.exp(-self.y_pos * s)
        return (self.v_cmd[0] + (self.v0[0] - self.v_cmd[0]) * k, self.v_cmd[1] + (self.v0[1] - self.v_cmd[1]) * k)

    def yaw_rate(self, t_s: float) -> float:
        s = max(t_s - self.t0_s, 0.0)
        j1 = self.yaw_rate0_radps + self.y_yaw * (self.yaw0_rad - self.yaw_target_rad)
        return (self.yaw_rate0_radps - self.y_yaw * j1 * s) * math.exp(-self.y_yaw * s)

    def state(self, t_s: float) -> tuple[float, float, float]:
        """(velocity x, velocity y, yaw rate) at t_s: ``velocity`` and ``yaw_rate`` in one call (1 kHz)."""
        vx, vy = self.velocity(t_s)
        return vx, vy, self.yaw_rate(t_s)


@dataclass(frozen=True)
class Blend:
    """Cross-fade from ``old`` to ``new`` with a weight rising linearly over [t0_s, t0_s + duration_s]."""

    old: "Plan | Blend"
    new: Plan
    t0_s: float
    duration_s: float

    def weight(self, t_s: float) -> float:
        return min(max((t_s - self.t0_s) / self.duration_s, 0.0), 1.0)

    def velocity(self, t_s: float) -> tuple[float, float]:
        w = self.weight(t_s)
        (ox, oy), (nx, ny) = self.old.velocity(t_s), self.new.velocity(t_s)
        return ((1.0 - w) * ox + w * nx, (1.0 - w) * oy + w * ny)

    def yaw_rate(self, t_s: float) -> float:
        w = self.weight(t_s)
        return (1.0 - w) * self.old.yaw_rate(t_s) + w * self.new.yaw_rate(t_s)

    def state(self, t_s: float) -> tuple[float, float, float]:
        """(velocity x, velocity y, yaw rate) at t_s, the weight and each plan evaluated once (the same arithmetic as
        ``velocity`` and ``yaw_rate``)."""
        w = self.weight(t_s)
        ox, oy, orate = self.old.state(t_s)
        nx, ny, nrate = self.new.state(t_s)
        return (1.0 - w) * ox + w * nx, (1.0 - w) * oy + w * ny, (1.0 - w) * orate + w * nrate


class SonicBase:
    """Base state of a G1 under SONIC; feed messages with ``receive`` and advance with ``step(t, dt)``.

    State after ``step``: ``p_xy`` (2,) [m], ``v_xy`` (2,) [m/s], ``yaw_rad``, ``yaw_rate_radps``, ``height_m``,
    ``vz_mps`` (what the G1 realises) and ``p_ref_xy``, ``yaw_ref_rad`` (the planner's reference motion, what
    g1_debug's ``base_trans_target`` carries). ``replans`` counts the plans made.
    """

    def __init__(self, config: SonicBaseConfig | None = None) -> None:
        self.config = config or SonicBaseConfig()
        self.resets = -1
        self.reset()

    def reset(self, p_xy: np.ndarray | None = None, yaw_rad: float = 0.0, t_s: float = 0.0) -> None:
        """Stand still at p_xy, yaw_rad; the planner phase and jitter stream of the n-th reset depend on (seed, n)
        alone, so an evaluation's trial sees the same timing whatever the trials before it did."""
        cfg = self.config
        self.resets += 1
        self._rng = np.random.default_rng([int(cfg.seed), 15, self.resets])
        self.p_xy = np.zeros(2) if p_xy is None else np.asarray(p_xy, dtype=float).copy()
        self.v_xy = np.zeros(2)
        self.yaw_rad = float(yaw_rad)
        self.yaw_rate_radps = 0.0
        self.height_m = SONIC_DEFAULT_HEIGHT_M
        self.vz_mps = 0.0
        self.p_ref_xy = self.p_xy.copy()
        self.yaw_ref_rad = self.yaw_rad
        self.replans = 0
        self._y_pos, self._y_yaw = spring_rate(cfg.position_halflife_s), spring_rate(cfg.heading_halflife_s)
        self._y_height = spring_rate(cfg.height_halflife_s)
        self.motion: Plan | Blend = self._plan(t_s, np.zeros(2), np.zeros(2), self.yaw_rad, 0.0, self.yaw_rad)
        self._pending: list[tuple[float, Plan]] = []  # (pick-up time, plan)
        self._latest: PlannerMessage | None = None
        self._last_receipt_s = -math.inf
        self._planned: PlannerMessage | None = None  # the message of the last replan
        self._timer_s = 0.0
        phase = cfg.planner_phase_s if cfg.planner_phase_s is not None else float(self._rng.uniform(0.0, cfg.planner_period_s))
        self._next_tick_s = t_s + phase  # the planner thread's own clock
        self._height_target_m = SONIC_DEFAULT_HEIGHT_M

    @property
    def active(self) -> PlannerMessage | None:
        """The message the last replan used (None: idle)."""
        return self._planned

    def receive(self, msg: PlannerMessage, t_s: float) -> None:
        """The latest message wins, as SONIC's movement-state buffer does."""
        self._latest = msg
        self._last_receipt_s = t_s

    def _plan(self, t0: float, v0: np.ndarray, v_cmd: np.ndarray, yaw0: float, rate0: float, yaw_target: float) -> Plan:
        yaw_target = yaw0 + wrap_angle(yaw_target - yaw0)  # the short way round, as the planner does
        return Plan(t0, (float(v0[0]), float(v0[1])), (float(v_cmd[0]), float(v_cmd[1])), float(yaw0), float(rate0),
                    float(yaw_target), self._y_pos, self._y_yaw)  # fmt: skip

    def _needs_replan(self, msg: PlannerMessage | None) -> bool:
        """SONIC's replan decision at a planner tick (g1_deploy_onnx_ref.cpp, Planner(): exact comparisons)."""
        cfg, last = self.config, self._planned
        mode = IDLE if msg is None else msg.mode
        last_mode = IDLE if last is None else last.mode
        if (msg is None) != (last is None) or mode != last_mode:
            return True
        if msg is None:
            return False
        if tuple(msg.facing) != tuple(last.facing) or msg.height != last.height:
            return True
        if mode not in MOVING_MODES:
            return False
        interval = cfg.replan_interval_run_s if mode == RUN else cfg.replan_interval_s
        timer = self._timer_s >= interval - 1e-9
        if timer:
            self._timer_s = 0.0
        return msg.speed != last.speed or tuple(msg.movement) != tuple(last.movement) or (timer and msg.speed != 0)

    def _tick(self, t_tick: float) -> None:
        cfg = self.config
        msg = self._latest
        if msg is not None and t_tick - self._last_receipt_s > cfg.command_timeout_s:
            msg = None  # the deploy drops to idle without messages
        self._timer_s += cfg.planner_period_s
        if not self._needs_replan(msg):
            return
        self._planned = msg
        self._timer_s = 0.0
        t_pick = t_tick + cfg.pickup_delay_s + float(self._rng.uniform(0.0, cfg.pickup_jitter_s))
        t_gen = t_pick + cfg.look_ahead_frames * cfg.control_period_s
        m = self.motion
        # The new plan's context is the playing motion at the generation frame (not the robot state).
        yaw_gen = self.yaw_ref_rad + 0.5 * (m.yaw_rate(t_tick) + m.yaw_rate(t_gen)) * (t_gen - t_tick)
        plan = self._plan(t_gen, m.velocity(t_gen), commanded_velocity(msg, cfg), yaw_gen, m.yaw_rate(t_gen),
                          target_heading(msg, yaw_gen))  # fmt: skip
        self._pending.append((t_pick, plan))
        self._height_target_m = target_height(msg)
        self.replans += 1

    def step(self, t_s: float, dt_s: float) -> None:
        """Advance from t_s to t_s + dt_s: planner ticks, plan pick-ups, the G1's envelope."""
        cfg = self.config
        while self._next_tick_s <= t_s + 1e-12:
            self._tick(self._next_tick_s)
            self._next_tick_s += cfg.planner_period_s
        while self._pending and self._pending[0][0] <= t_s + 1e-12:
            _, plan = self._pending.pop(0)
            self.motion = Blend(self._collapse(self.motion, t_s), plan, plan.t0_s, cfg.blend_frames * cfg.control_period_s)
        if isinstance(self.motion, Blend):
            self.motion = self._collapse(self.motion, t_s)
        t1 = t_s + dt_s
        vx_ref, vy_ref, rate_ref = self.motion.state(t1)
        v_ref = (vx_ref, vy_ref)
        self.p_ref_xy = np.array([float(self.p_ref_xy[0]) + v_ref[0] * dt_s, float(self.p_ref_xy[1]) + v_ref[1] * dt_s])
        self.yaw_ref_rad = self.yaw_ref_rad + rate_ref * dt_s
        self._advance_realised(v_ref, rate_ref, dt_s)
        # Pelvis height: a critically damped spring towards the mode's height.
        a_z = -2.0 * self._y_height * self.vz_mps - self._y_height**2 * (self.height_m - self._height_target_m)
        self.vz_mps += a_z * dt_s
        self.height_m += self.vz_mps * dt_s

    @staticmethod
    def _collapse(m: Plan | Blend, t_s: float) -> Plan | Blend:
        """Drop finished cross-fades (the new plan alone remains)."""
        if isinstance(m, Blend):
            if m.weight(t_s) >= 1.0:
                return m.new
            old = SonicBase._collapse(m.old, t_s)
            return m if old is m.old else Blend(old, m.new, m.t0_s, m.duration_s)
        return m

    def _advance_realised(self, v_ref: tuple[float, float], rate_ref: float, dt: float) -> None:
        """The G1 follows the reference inside its envelope (acceleration in the pelvis frame, speed, yaw)."""
        cfg = self.config
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        vx, vy = float(self.v_xy[0]), float(self.v_xy[1])
        dvx, dvy = v_ref[0] - vx, v_ref[1] - vy
        a_fwd, a_lat = (c * dvx + s * dvy) / dt, (-s * dvx + c * dvy) / dt
        a_fwd = min(max(a_fwd, -cfg.max_accel_backward_mps2), cfg.max_accel_forward_mps2)
        a_lat = min(max(a_lat, -cfg.max_accel_lateral_mps2), cfg.max_accel_lateral_mps2)
        nx, ny = vx + dt * (c * a_fwd - s * a_lat), vy + dt * (s * a_fwd + c * a_lat)
        speed = math.hypot(nx, ny)
        if speed > cfg.max_speed_mps:
            nx, ny = nx * cfg.max_speed_mps / speed, ny * cfg.max_speed_mps / speed
        self.p_xy = np.array([self.p_xy[0] + 0.5 * (vx + nx) * dt, self.p_xy[1] + 0.5 * (vy + ny) * dt])
        self.v_xy = np.array([nx, ny])
        alpha = min(max((rate_ref - self.yaw_rate_radps) / dt, -cfg.max_yaw_accel_radps2), cfg.max_yaw_accel_radps2)
        rate = min(max(self.yaw_rate_radps + alpha * dt, -cfg.max_yaw_rate_radps), cfg.max_yaw_rate_radps)
        self.yaw_rad = wrap_angle(self.yaw_rad + 0.5 * (self.yaw_rate_radps + rate) * dt)
        self.yaw_rate_radps = rate
