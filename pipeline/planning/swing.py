"""Swing state machine (paper V-B): READY -> APPROACH -> SWING (COCK, CONTACT, FOLLOW_THROUGH) -> RECOVER -> READY.

The swing is anchored on the predicted contact time t_hit. Keyframe times, with w the
half width of the impact window (also the forward-swing duration, cock pose -> contact):

    t_start            COCK begins (ready pose), nominally t_hit - lead_time_s
    t_cock = t_hit - w COCK ends, CONTACT begins (cock pose)
    t_hit              contact pose, the midpoint of CONTACT
    t_hit + w          CONTACT ends, FOLLOW_THROUGH begins
    t_follow_end       follow-through pose, RECOVER begins
    t_recover_end      ready pose again, READY

The machine commits from APPROACH to COCK when the base is within tolerance of its target
and t_hit - now <= lead_time_s, or at the last moment a swing still fits whatever the base
error (the plan is valid, so the arm covers the rest); a late commit compresses the backswing (never below
min_backswing_s). Until CONTACT begins it re-times the swing onto the plan's t_hit and takes
the refined contact geometry; from CONTACT on (the forward swing) the timeline and, by default,
the contact geometry are frozen. Once swinging it always finishes (plan loss is ignored);
only an e-stop interrupts, into STOPPED, which returns to READY when the e-stop is released.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

from pipeline.frames import wrap_angle
from pipeline.planning.plan import SwingPhase

if TYPE_CHECKING:
    from pipeline.planning.base_motion import BasePose
    from pipeline.planning.plan import InterceptPlan, Plan

__all__ = ["SwingConfig", "SwingEvent", "SwingPhase", "SwingStateMachine", "SwingStatus", "SwingTimeline", "make_timeline"]


@dataclass(frozen=True, kw_only=True)
class SwingConfig:
    """Swing template timing and commit tolerances.

    backswing_s: ready -> cock duration of a full backswing [s]
    forward_swing_s: cock -> contact duration w (half the impact window) [s]
    follow_through_s: extra time after the impact window to reach the follow pose [s]
    recover_s: follow -> ready duration [s]
    min_backswing_s: shortest backswing a late commit may compress to [s]
    position_tolerance_m: base distance to p_base_des allowed at commit [m]
    yaw_tolerance_rad: base heading error to psi_des allowed at commit [rad]
    approach_timeout_s: time in APPROACH without a valid plan before falling back to READY [s]
    retime_limit_s: largest t_hit change accepted during COCK; bigger jumps keep the old timing [s]
    min_ball_separation_s: a plan whose t_hit is this close to the last contact is the same ball [s]
    refine_in_contact: keep refining the contact geometry from the plan during the forward swing [-];
        off freezes it at the cock pose, so the arm stays rigid while the waist drives the stroke (a
        refinement in the last forward_swing_s re-solves a torque-saturated arm mid-stroke and turns the face)
    last_chance_margin_s: once t_hit - now <= forward_swing_s + min_backswing_s + this, a valid plan is
        committed even with the base outside tolerance: the planner has found the contact within the
        arm's reach from where the base gets to, and waiting longer only leaves no swing at all, >= 0 [s]

    docs/BENCHMARKS.md ("Why the defaults") has the trials behind refine_in_contact and last_chance_margin_s.
    """

    backswing_s: float = 0.45
    forward_swing_s: float = 0.20
    follow_through_s: float = 0.10
    recover_s: float = 0.40
    min_backswing_s: float = 0.15
    position_tolerance_m: float = 0.30
    yaw_tolerance_rad: float = 0.35
    approach_timeout_s: float = 0.5
    retime_limit_s: float = 0.06
    min_ball_separation_s: float = 0.6
    last_chance_margin_s: float = 0.15
    refine_in_contact: bool = False

    @property
    def lead_time_s(self) -> float:
        """Nominal time from swing start to contact: backswing + forward swing [s]."""
        return self.backswing_s + self.forward_swing_s


class SwingTimeline(NamedTuple):
    """Keyframe times of one swing [s] (see the module docstring)."""

    t_start_s: float
    t_cock_s: float
    t_contact_s: float
    t_contact_end_s: float
    t_follow_end_s: float
    t_recover_end_s: float


class SwingStatus(NamedTuple):
    """Snapshot of the state machine.

    t_s: time of the step [s]; phase: current phase; progress: fraction of the phase elapsed in [0, 1]
    (0 in phases without a duration); t_swing_start_s: start of the current/last swing [s] (nan before
    the first); timeline: keyframes of the current/last swing (None before the first);
    committed_plan: the plan the swing executes (refined until contact, then frozen; None when idle)
    """

    t_s: float
    phase: SwingPhase
    progress: float
    t_swing_start_s: float
    timeline: SwingTimeline | None
    committed_plan: InterceptPlan | None = None


class SwingEvent(NamedTuple):
    """A phase transition at t_s [s] with the reason it happened."""

    t_s: float
    from_phase: SwingPhase
    to_phase: SwingPhase
    reason: str


def make_timeline(t_start_s: float, t_hit_s: float, config: SwingConfig) -> SwingTimeline:
    """Keyframes of a swing that starts at t_start_s and makes contact at t_hit_s."""
    w = config.forward_swing_s
    t_follow_end = t_hit_s + w + config.follow_through_s
    return SwingTimeline(t_start_s, t_hit_s - w, t_hit_s, t_hit_s + w, t_follow_end, t_follow_end + config.recover_s)


def _progress(t: float, t0: float, t1: float) -> float:
    return 0.0 if t1 <= t0 else min(max((t - t0) / (t1 - t0), 0.0), 1.0)


class SwingStateMachine:
    """Pure phase logic: feed it time, the active plan and the base pose; it returns status and events."""

    def __init__(self, config: SwingConfig = SwingConfig()) -> None:
        self.config = config
        self.phase = SwingPhase.READY
        self.timeline: SwingTimeline | None = None
        self.committed_plan: InterceptPlan | None = None
        self._t_last_valid_plan = -math.inf
        self._t_last_contact = -math.inf

    def reset(self) -> None:
        """Back to READY, forgetting the current swing."""
        self.__init__(self.config)

    def step(
        self, t_s: float, plan: Plan | None, base_pose: BasePose, *, estop: bool = False
    ) -> tuple[SwingStatus, list[SwingEvent]]:
        """Advance to time t_s [s] given the active plan (None or a NoPlan when there is none)."""
        events: list[SwingEvent] = []

        def go(to: SwingPhase, reason: str) -> None:
            events.append(SwingEvent(t_s, self.phase, to, reason))
            self.phase = to

        valid = plan is not None and plan.valid
        if valid:
            self._t_last_valid_plan = t_s
        if estop and self.phase != SwingPhase.STOPPED:
            self.committed_plan = None
            go(SwingPhase.STOPPED, "e-stop")
        # Several transitions may fall into one step (e.g. a long step); loop until stable.
        for _ in range(8):
            before = self.phase
            self._transition(t_s, plan if valid else None, base_pose, estop, go)
            if self.phase == before:
                break
        return self._status(t_s), events

    def _transition(self, t: float, plan: InterceptPlan | None, pose: BasePose, estop: bool, go) -> None:
        cfg, tl = self.config, self.timeline
        phase = self.phase
        if phase == SwingPhase.STOPPED:
            if not estop:
                go(SwingPhase.READY, "e-stop released")
        elif phase == SwingPhase.READY:
            if plan is not None and plan.t_hit_s > self._t_last_contact + cfg.min_ball_separation_s:
                go(SwingPhase.APPROACH, f"valid plan, t_hit in {plan.t_hit_s - t:.3f} s")
        elif phase == SwingPhase.APPROACH:
            if plan is None:
                if t - self._t_last_valid_plan > cfg.approach_timeout_s:
                    go(SwingPhase.READY, f"no valid plan for {t - self._t_last_valid_plan:.2f} s")
                return
            lead = plan.t_hit_s - t
            if lead < cfg.forward_swing_s + cfg.min_backswing_s:
                if lead < -cfg.forward_swing_s:
                    go(SwingPhase.READY, "contact time passed without a swing")
                return
            last_chance = lead <= cfg.forward_swing_s + cfg.min_backswing_s + cfg.last_chance_margin_s
            if lead <= cfg.lead_time_s and (last_chance or self._base_in_tolerance(plan, pose)):
                # A commit later than t_hit - lead_time_s starts now with a compressed backswing.
                self.timeline = make_timeline(t, plan.t_hit_s, cfg)
                self.committed_plan = plan
                go(SwingPhase.COCK, f"base in tolerance, t_hit in {lead:.3f} s")
        elif phase == SwingPhase.COCK:
            if plan is not None and abs(plan.t_hit_s - tl.t_contact_s) <= cfg.retime_limit_s:
                # Re-time onto the refined t_hit, keeping the backswing at least min_backswing_s long.
                if plan.t_hit_s - cfg.forward_swing_s - tl.t_start_s >= cfg.min_backswing_s:
                    self.timeline = tl = make_timeline(tl.t_start_s, plan.t_hit_s, cfg)
                    self.committed_plan = plan
            if t >= tl.t_cock_s:
                go(SwingPhase.CONTACT, "cock pose reached")
        elif phase == SwingPhase.CONTACT:
            if cfg.refine_in_contact and plan is not None and t < tl.t_contact_s and abs(plan.t_hit_s - tl.t_contact_s) <= cfg.retime_limit_s:
                self.committed_plan = plan  # refine the contact geometry, keep the frozen timing
            if t >= tl.t_contact_end_s:
                self._t_last_contact = tl.t_contact_s
                go(SwingPhase.FOLLOW_THROUGH, "impact window passed")
        elif phase == SwingPhase.FOLLOW_THROUGH:
            if t >= tl.t_follow_end_s:
                go(SwingPhase.RECOVER, "follow-through done")
        elif phase == SwingPhase.RECOVER:
            if t >= tl.t_recover_end_s:
                self.committed_plan = None
                go(SwingPhase.READY, "recovered")

    def _base_in_tolerance(self, plan: InterceptPlan, pose: BasePose) -> bool:
        dx = float(plan.p_world_base_des[0]) - pose.x_m
        dy = float(plan.p_world_base_des[1]) - pose.y_m
        yaw_error = abs(wrap_angle(plan.psi_des_rad - pose.yaw_rad))
        return math.hypot(dx, dy) <= self.config.position_tolerance_m and yaw_error <= self.config.yaw_tolerance_rad

    def _status(self, t: float) -> SwingStatus:
        tl = self.timeline
        phase = self.phase
        progress = 0.0
        if tl is not None:
            spans = {
                SwingPhase.COCK: (tl.t_start_s, tl.t_cock_s),
                SwingPhase.CONTACT: (tl.t_cock_s, tl.t_contact_end_s),
                SwingPhase.FOLLOW_THROUGH: (tl.t_contact_end_s, tl.t_follow_end_s),
                SwingPhase.RECOVER: (tl.t_follow_end_s, tl.t_recover_end_s),
            }
            if phase in spans:
                progress = _progress(t, *spans[phase])
        plan = self.committed_plan if (phase.is_swinging or phase == SwingPhase.RECOVER) else None
        return SwingStatus(t, phase, progress, tl.t_start_s if tl is not None else math.nan, tl, plan)
