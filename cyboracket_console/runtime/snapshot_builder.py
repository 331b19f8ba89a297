"""Builds the immutable Snapshot from a frozen view of the runtime that the runtime hands it each snapshot tick.

The builder never sees the runtime: ``build(view)`` reads a RuntimeView (values taken on the
scheduler thread) and the short histories the loops noted (measurements, swing events, outcomes).
"""
from __future__ import annotations

import math
import time
from collections import Counter, deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from cyboracket_console.runtime.snapshot import (
    BallView,
    CameraView,
    PlanView,
    PredictionView,
    RobotView,
    SessionStats,
    Snapshot,
    SwingView,
    TargetsView,
)
from cyboracket_console.runtime.snapshot import LoopMetrics, SessionState

if TYPE_CHECKING:
    from cyboracket_console.runtime.backends import RobotSample
    from pipeline.core import CommandCycle, PlanCycle
    from pipeline.estimation.ekf import BallEstimate

_EMPTY3 = np.zeros((0, 3))
CAMERA_VIEW_WIDTH_PX = 212


def _frozen(a: np.ndarray | None) -> np.ndarray | None:
    if a is None:
        return None
    out = np.array(a, dtype=float, copy=True)
    out.flags.writeable = False
    return out


@dataclass(frozen=True, kw_only=True)
class RuntimeView:
    """What the runtime hands the builder at a snapshot tick: values, not the runtime's objects' insides.

    t_s: runtime clock [s] (may be -inf before the backend's clock starts); state, backend_name,
    realtime: the session; robot: the newest robot state (or None); estimate: the filter's posterior
    (or None); last_plan / last_command: the core's latest cycles (immutable, or None); fallback:
    the planner's fallback plan (or None); swing_phase: the swing machine's phase name;
    hit_height_m: the hit plane's height [m]; metrics: frozen LoopMetrics; params: the registry's
    values of the live config; errors: recent error lines; recording_path: the MCAP file, or None;
    footsteps: the backend's planted and planned feet ({"planted": [...], "planned": [...]}, see RobotView),
    or None where it has none.
    """

    t_s: float
    state: SessionState
    backend_name: str
    realtime: bool
    robot: RobotSample | None
    estimate: BallEstimate | None
    last_plan: PlanCycle | None
    fallback: Any | None
    last_command: CommandCycle | None
    swing_phase: str
    hit_height_m: float
    metrics: LoopMetrics
    params: dict[str, Any]
    errors: tuple[str, ...]
    recording_path: str | None
    footsteps: dict | None = None


def _feet(footsteps: dict | None) -> tuple[tuple, tuple]:
    """(planted, planned) as RobotView keeps them, from a backend's footsteps dict; finite entries only."""
    if not footsteps:
        return (), ()
    planted, planned = [], []
    for side, p, yaw in footsteps.get("planted", ()):
        p = tuple(float(c) for c in p)
        if len(p) == 3 and all(math.isfinite(c) for c in p) and math.isfinite(float(yaw)):
            planted.append((str(side), p, float(yaw)))
    for side, p in footsteps.get("planned", ()):
        p = tuple(float(c) for c in p)
        if len(p) == 3 and all(math.isfinite(c) for c in p):
            planned.append((str(side), p))
    return tuple(planted), tuple(planned)


class SnapshotBuilder:
    """Keeps the short histories a Snapshot shows (measurements, swing events, outcomes) and builds Snapshots."""

    def __init__(self) -> None:
        self._seq = 0
        self.measured: deque[np.ndarray] = deque(maxlen=60)
        self.rejected: deque[np.ndarray] = deque(maxlen=30)
        self.d2: deque[float] = deque(maxlen=60)
        self.d2_t_s: deque[float] = deque(maxlen=60)  # the measurement time of each d^2 [s]
        self.d2_accepted: deque[bool] = deque(maxlen=60)  # whether that measurement passed the gate
        self.swing_events: deque[Any] = deque(maxlen=20)
        self._camera: CameraView | None = None
        self._truth: np.ndarray | None = None
        self.trials = 0
        self.hits = 0
        self.returns = 0
        self.misses: Counter = Counter()
        self.last_outcome: dict[str, Any] | None = None
        self.outcomes: list[dict[str, Any]] = []  # every trial of the session, in order

    # --- notes from the loops -------------------------------------------------------------------
    def note_camera(self, sample, result) -> None:
        self._truth = None if sample.truth_world is None else np.asarray(sample.truth_world, dtype=float)
        if sample.frame is None:
            return
        rgb = sample.frame.rgb
        stride = max(1, rgb.shape[1] // CAMERA_VIEW_WIDTH_PX)
        small = np.ascontiguousarray(rgb[::stride, ::stride])
        small.flags.writeable = False
        scale = 1.0 / stride
        box = centre = conf = None
        if result is not None and result.tracked is not None:
            b = result.tracked.box
            box = tuple(float(x) * scale for x in b)
            centre = (float(result.tracked.center_uv[0]) * scale, float(result.tracked.center_uv[1]) * scale)
            conf = float(result.tracked.confidence)
        self._camera = CameraView(t_s=sample.t_s, rgb=small, box=box, track_centre=centre, confidence=conf, scale=scale)

    def note_measurement(self, p_world: np.ndarray, step, t_s: float = math.nan) -> None:
        """A measurement p_world (3,) [m] taken at t_s [s] and what the filter did with it (FilterStep)."""
        (self.measured if step.accepted else self.rejected).append(np.asarray(p_world, dtype=float).copy())
        if step.mahalanobis_sq is not None:
            self.d2.append(float(step.mahalanobis_sq))
            self.d2_t_s.append(float(t_s))
            self.d2_accepted.append(bool(step.accepted))

    def note_swing_event(self, ev) -> None:
        self.swing_events.append({"t_s": ev.t_s, "from_phase": ev.from_phase.name, "to_phase": ev.to_phase.name,
                                  "reason": ev.reason})  # fmt: skip

    def note_outcome(self, ev: dict[str, Any]) -> None:
        self.trials += 1
        self.hits += int(bool(ev.get("hit")))
        self.returns += int(bool(ev.get("returned")))
        if not ev.get("hit"):
            self.misses[str(ev.get("reason"))] += 1
        self.last_outcome = dict(ev)
        self.outcomes.append(dict(ev))

    # --- the snapshot ---------------------------------------------------------------------------
    def build(self, view: RuntimeView) -> Snapshot:
        """The Snapshot of ``view`` and the histories; arrays are read-only copies."""
        self._seq += 1
        robot = None
        r = view.robot
        if r is not None:
            planted, planned = _feet(view.footsteps)
            robot = RobotView(q_joints=_frozen(r.q_joints), T_world_pelvis=_frozen(r.T_world_pelvis),
                              T_world_camera=_frozen(r.T_world_camera), T_world_racket=_frozen(r.T_world_racket),
                              feet_planted=planted, feet_planned=planned)  # fmt: skip
        est = view.estimate
        ball = BallView(
            measured_world=_frozen(np.array(self.measured)) if self.measured else _EMPTY3,
            rejected_world=_frozen(np.array(self.rejected)) if self.rejected else _EMPTY3,
            p_world=None if est is None else _frozen(est.p_world), v_world=None if est is None else _frozen(est.v_world),
            P_pos=None if est is None else _frozen(est.P_pos), confidence=0.0 if est is None else float(est.confidence),
            mahalanobis_sq=_frozen(np.array(self.d2)), truth_world=_frozen(self._truth),
            mahalanobis_t_s=_frozen(np.array(self.d2_t_s, dtype=float)),
            mahalanobis_accepted=_frozen(np.array(self.d2_accepted, dtype=bool)),
        )  # fmt: skip
        prediction = None
        plans = PlanView(current=None, fallback=view.fallback)
        lp = view.last_plan
        if lp is not None:
            plans = PlanView(current=lp.plan, fallback=view.fallback)
            if lp.prediction is not None:
                pr, ex = lp.prediction, lp.export
                prediction = PredictionView(
                    trajectory_world=_frozen(pr.p_world),
                    landing_world=None if pr.landing is None else _frozen(pr.landing.p_world),
                    landing_t_s=None if pr.landing is None else float(pr.landing.t_s),
                    crossings_world=_frozen(np.array([c.p_world for c in pr.crossings])) if pr.crossings else _EMPTY3,
                    hit_height_m=float(view.hit_height_m), export_ok=bool(ex.ok), export_reasons=tuple(ex.reasons),
                )  # fmt: skip
        lc = view.last_command
        status = lc.status if lc is not None else None
        swing = SwingView(phase=view.swing_phase, progress=0.0 if status is None else float(status.progress),
                          events=tuple(self.swing_events))  # fmt: skip
        targets = None
        if lc is not None and r is not None:
            T = r.T_world_pelvis
            cmd = lc.command
            targets = TargetsView(T_world_head=_frozen(T @ cmd.T_pelvis_head), T_world_left_wrist=_frozen(T @ cmd.T_pelvis_left_wrist),
                                  T_world_right_wrist=_frozen(T @ cmd.T_pelvis_right_wrist),
                                  base_height_m=float(cmd.base_height_m), nav_speed_mps=float(cmd.nav.speed_mps),
                                  nav_mode=cmd.nav.mode.name)  # fmt: skip
        stats = SessionStats(trials=self.trials, hits=self.hits, returns=self.returns, misses=dict(self.misses),
                             last_outcome=self.last_outcome)  # fmt: skip
        t = view.t_s
        return Snapshot(
            seq=self._seq, t_s=float(t) if math.isfinite(t) else 0.0, wall_time_s=time.time(), state=view.state,
            backend=view.backend_name, realtime=bool(view.realtime), robot=robot, ball=ball, prediction=prediction,
            plans=plans, swing=swing, targets=targets, camera=self._camera, stats=stats, metrics=view.metrics,
            params=view.params, errors=view.errors, recording_path=view.recording_path,
        )  # fmt: skip
