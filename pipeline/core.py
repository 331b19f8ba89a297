"""The paper's chain sequenced once, split by its three loops (V-B); pure of threads and IO.

``perceive_frame`` (perception loop, per RGB-D frame): the perception front end (detector, task
filter, 2D tracker, depth, back-projection) -> 3D measurement -> BallFilter. ``perceive`` (per
camera frame when the source measures in 3D itself): 3D measurement -> BallFilter.
``plan`` (planning loop): estimate at now -> rollout over the band of hitting heights ->
export gate -> interception planner (current + fallback plan). ``command`` (command loop):
swing state machine -> task-space targets -> SONIC PlannerMessage. ``step`` runs all three for
one tick: the single-rate form that sim.evaluation drives. The runtime's loops and the batch
evaluation both use this class, so what is evaluated is what runs in the console.
"""
from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass

import numpy as np

from pipeline.config import PipelineConfig
from pipeline.estimation.ekf import BallEstimate, BallFilter, FilterStep
from pipeline.estimation.prediction import ExportDecision, Prediction, export_gate, rollout
from pipeline.planning.base_motion import BasePose, BaseVelocityEstimator
from pipeline.planning.command import NavCommand, TaskSpaceCommand
from pipeline.planning.intercept import InterceptPlanner, provisional_pursuit
from pipeline.planning.plan import NoPlan, Plan, ReachRegion, SwingPhase
from pipeline.planning.swing import SwingEvent, SwingStateMachine, SwingStatus
from pipeline.planning.targets import compute_task_command
from pipeline.robot import RACKET_CENTRE_IN_WRIST_M, SONIC_RIGHT_WRIST_OFFSET_M
from pipeline.sonic.mapping import task_command_to_planner
from pipeline.sonic.protocol import PlannerMessage, encode_planner

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PlanCycle:
    """One planning cycle: the estimate used, its rollout and export decision, the plan (or NoPlan)."""

    t_s: float
    estimate: BallEstimate | None
    prediction: Prediction | None
    export: ExportDecision | None
    plan: Plan


@dataclass(frozen=True)
class CommandCycle:
    """One command cycle: swing status and events, u_plan and the SONIC message for it."""

    t_s: float
    status: SwingStatus
    events: tuple[SwingEvent, ...]
    command: TaskSpaceCommand
    message: PlannerMessage


@dataclass(frozen=True)
class FrameStep:
    """One RGB-D frame through the front end and, when it measured the ball, the filter.

    perception: the front end's PerceptionResult; measurement: (p_world (3,) [m], R_world (3, 3)
    [m^2]) or None; filter_step: the filter's step, None without a usable measurement; dropped:
    why a measurement did not reach the filter (non-finite), else None.
    """

    t_s: float
    perception: object
    measurement: tuple[np.ndarray, np.ndarray] | None
    filter_step: FilterStep | None
    dropped: str | None = None


class CoreInputError(ValueError):
    """Input the core cannot use (a frame without a valid camera pose, ...)."""


@dataclass(frozen=True)
class StepOutput:
    """sim.evaluation.PipelineOutput's fields (structural match) for the single-rate ``step``."""

    planner_bytes: bytes | None
    plan_valid: bool
    swing_active: bool


class PipelineCore:
    """Owns filter, planner and swing machine; one thread (the runtime's loop) calls it."""

    @classmethod
    def for_kinematics(cls, kinematics, config: PipelineConfig | None = None, *, frontend=None) -> "PipelineCore":
        """A core whose reach region is the racket contact point's, sampled from the G1 kinematics."""
        return cls(config or PipelineConfig(), racket_reach_region(kinematics), frontend=frontend)

    def __init__(self, config: PipelineConfig, reach: ReachRegion, *, frontend=None) -> None:
        """frontend: the perception front end of RGB-D frames (pipeline.perception.frontend); None
        builds one from ``config.perception`` on the first frame (loading the detector's weights)."""
        self.config = config
        self.reach = reach
        self._frontend = frontend
        self.filter = BallFilter(config.estimation)
        self.planner = InterceptPlanner(reach, config.planner)
        self.swing = SwingStateMachine(config.swing)
        self.last_plan: PlanCycle | None = None
        self.last_command: CommandCycle | None = None
        self._prev_nav: NavCommand | None = None
        self._t_prev_cmd: float | None = None
        self._base_velocity = BaseVelocityEstimator()
        self._v_base: tuple[float, np.ndarray | None] | None = None  # (t [s], planar base velocity (2,) [m/s])
        self.plan_invalidated_reason: str | None = None

    def reset(self) -> None:
        """Forget the ball, the plans and the swing (a new trial)."""
        self.filter.reset()
        self.planner.reset()
        self.swing.reset()
        if self._frontend is not None:
            self._frontend.reset()
        self.last_plan = None
        self.last_command = None
        self._prev_nav = None
        self._t_prev_cmd = None
        self._base_velocity.reset()
        self._v_base = None
        self.plan_invalidated_reason = None

    def set_config(self, config: PipelineConfig) -> None:
        """Live tuning: every stage gets its new config; track, plans and swing are kept.

        The swing machine's config is replaced in place because its timeline is anchored on it
        (a new machine would drop a swing in progress).
        """
        self.config = config
        self.filter.set_config(config.estimation)
        self.planner.config = config.planner
        self.swing.config = config.swing
        if self._frontend is not None and hasattr(self._frontend, "set_config"):
            self._frontend.set_config(config.perception)

    @property
    def frontend(self):
        """The perception front end (built from ``config.perception`` on first use)."""
        if self._frontend is None:
            from pipeline.perception.frontend import PerceptionFrontend

            self._frontend = PerceptionFrontend(self.config.perception)
        return self._frontend

    # --- perception loop ------------------------------------------------------------------------
    def perceive(self, t_s: float, p_world: np.ndarray, R_world: np.ndarray | None) -> FilterStep:
        """One 3D measurement taken at t_s [s]: position (3,) [m], covariance (3, 3) [m^2]."""
        return self.filter.step(t_s, p_world, R_world)

    def base_velocity(self, t_s: float, pose: BasePose) -> np.ndarray | None:
        """The base's planar velocity (2,) [m/s] at t_s from the pelvis poses seen so far (None: unknown).

        The one estimate both loops use (planner feasibility and the targets): a pose at a newer time is
        added to the estimator; at the same or an older time the latest estimate is returned."""
        if self._v_base is None or t_s > self._v_base[0]:
            self._v_base = (float(t_s), self._base_velocity.update(t_s, pose.p_world_xy))
        return self._v_base[1]

    def perceive_frame(self, t_s: float, frame, T_world_camera: np.ndarray) -> FrameStep:
        """One RGB-D frame captured at t_s [s] on the pipeline's clock, seen from T_world_camera (4, 4).

        The front end keeps its own 2D track on the frame's clock (``frame.t_s``); the filter gets
        the measurement at ``t_s``. Raises CoreInputError for a missing or non-finite camera pose:
        a pose is never invented (a measurement from a guessed pose is a wrong ball position).
        """
        T = None if T_world_camera is None else np.asarray(T_world_camera, dtype=float)
        if T is None or T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise CoreInputError(f"frame {getattr(frame, 'frame_id', '?')} needs a finite (4, 4) T_world_camera, "
                                 f"got {None if T is None else T.shape}")  # fmt: skip
        result = self.frontend.process(frame, T)
        m = result.measurement
        if m is None:
            return FrameStep(t_s, result, None, None)
        p, R = np.asarray(m.p_world, dtype=float), np.asarray(m.R_world, dtype=float)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(R))):
            return FrameStep(t_s, result, (p, R), None, dropped="non-finite")
        return FrameStep(t_s, result, (p, R), self.perceive(t_s, p, R))

    # --- planning loop --------------------------------------------------------------------------
    def plan(self, t_s: float, T_world_pelvis: np.ndarray, *, invalid_reason: str | None = None) -> PlanCycle:
        """Plan at t_s; ``invalid_reason`` (e.g. a stale camera) withholds the crossings from the planner."""
        cfg = self.config
        estimate = self.filter.predict_to(t_s) if self.filter.initialised else None
        prediction = export = None
        crossings: tuple = ()
        provisional: tuple = ()
        if estimate is not None:
            prediction = rollout(t_s, estimate.x, cfg.estimation.model, cfg.prediction, bounces_so_far=estimate.bounces)
            export = export_gate(prediction, estimate.P_pos, t_s, T_world_pelvis, cfg.prediction, cfg.planner.export_window_s)
            if export.ok and invalid_reason is None:
                crossings = prediction.crossings
            elif invalid_reason is None:
                provisional = prediction.crossings
        phase = self.swing.phase
        pose = BasePose.from_transform(T_world_pelvis)
        z0 = cfg.prediction.hit_height_m
        v_base = self.base_velocity(t_s, pose)
        plan = self.planner.update(t_s, crossings, pose, phase, hit_height_m=z0, v_world_base_xy=v_base)
        if provisional and isinstance(plan, NoPlan) and plan.pursuit is None and cfg.planner.preposition_laterally:
            target = provisional_pursuit(provisional, pose, cfg.planner, z0)
            if target is not None:
                plan = dataclasses.replace(plan, pursuit=target)
        if invalid_reason is not None:
            # A stale camera invalidates the plan outright (no fallback either): the swing FSM sees none.
            plan = NoPlan.because(t_s, (invalid_reason,), phase)
        self.plan_invalidated_reason = invalid_reason
        self.last_plan = PlanCycle(t_s, estimate, prediction, export, plan)
        return self.last_plan

    # --- command loop ---------------------------------------------------------------------------
    def command(self, t_s: float, T_world_pelvis: np.ndarray, *, estop: bool = False) -> CommandCycle:
        """Swing FSM, u_plan and the SONIC message at t_s (uses the latest plan and ball estimate)."""
        cfg = self.config
        plan = self.last_plan.plan if self.last_plan is not None else None
        pose = BasePose.from_transform(T_world_pelvis)
        status, events = self.swing.step(t_s, plan, pose, estop=estop)
        estimate = self.filter.predict_to(t_s) if self.filter.initialised else None
        dt = None if self._t_prev_cmd is None else t_s - self._t_prev_cmd
        self._t_prev_cmd = t_s
        v_base = self.base_velocity(t_s, pose)
        cmd = compute_task_command(
            plan, status, estimate, T_world_pelvis, cfg.targets, swing=cfg.swing, limits=cfg.planner.limits,
            previous_nav=self._prev_nav, dt_s=dt, v_world_base_xy=v_base,
        )  # fmt: skip
        self._prev_nav = cmd.nav
        message = task_command_to_planner(cmd, cfg.sonic.mapping)
        self.last_command = CommandCycle(t_s, status, tuple(events), cmd, message)
        return self.last_command

    # --- single-rate drop-in for sim.evaluation -------------------------------------------------
    def step(self, inp) -> StepOutput:
        """Perceive (if a measurement came), plan and command at ``inp.t_s`` (sim.evaluation.PipelineInput)."""
        if inp.measurement is not None:
            t_meas, p, R = inp.measurement
            self.perceive(t_meas, p, R)
        cycle = self.plan(inp.t_s, inp.T_world_pelvis)
        out = self.command(inp.t_s, inp.T_world_pelvis)
        return StepOutput(encode_planner(out.message), bool(cycle.plan.valid), bool(out.status.phase.is_swinging))

    @property
    def phase(self) -> SwingPhase:
        return self.swing.phase

    def plan_valid(self) -> bool:
        return self.last_plan is not None and bool(self.last_plan.plan.valid)


def plan_summary(plan: Plan | None) -> dict | None:
    """JSON-ready summary of a plan (or NoPlan) for recording and display."""
    if plan is None:
        return None
    if isinstance(plan, NoPlan):
        return {
            "t_plan_s": plan.t_plan_s, "valid": False, "is_fallback": False, "mode": SwingPhase(plan.mode).name,
            "reasons": list(plan.reasons),
            "pursuit_base_xy": None if plan.pursuit is None else plan.pursuit.p_world_base_xy,
            "pursuit_yaw_rad": None if plan.pursuit is None else plan.pursuit.yaw_rad,
        }  # fmt: skip
    return {
        "t_plan_s": plan.t_plan_s, "t_hit_s": plan.t_hit_s, "valid": bool(plan.valid), "is_fallback": bool(plan.is_fallback),
        "p_world_hit": plan.p_world_hit, "v_world_hit": plan.v_world_hit, "p_world_base_des": plan.p_world_base_des,
        "psi_des_rad": plan.psi_des_rad, "base_height_m": plan.base_height_m, "racket_speed_mps": plan.racket_speed_mps,
        "after_bounce": bool(plan.after_bounce), "mode": SwingPhase(plan.mode).name, "reasons": list(plan.reasons),
    }  # fmt: skip


def racket_reach_region(kinematics) -> ReachRegion:
    """The right arm's reach region for the racket's string-bed centre (the planner's contact point)."""
    from pipeline.kinematics.reach import ReachConfig, build_reach_region

    # The reach region is sampled at SONIC's wrist point; the racket centre lies this much further along the hand.
    config = ReachConfig(num_samples=20_000, racket_offset_m=RACKET_CENTRE_IN_WRIST_M[0] - SONIC_RIGHT_WRIST_OFFSET_M[0])
    return build_reach_region(kinematics, config)

