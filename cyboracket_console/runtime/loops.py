"""The runtime: one owner of pipeline state running the paper's three loops (V-B); a facade over its parts.

Parts: ``Scheduler`` (scheduler.py: due times, the tick's order, lockstep and real-time pacing),
``Session`` (session.py: the command-type -> handler table, state transitions, safe stop,
backend switch), ``LoopSteps`` (steps.py: the loops' bodies) with its ``PlanWorker``
(plan_worker.py: re-planning off the command loop in real time), ``SnapshotBuilder``
(snapshot_builder.py: a Snapshot from a frozen RuntimeView) and ``payloads`` (the MCAP payloads).

Readers call ``snapshot()`` (an immutable Snapshot swapped by reference) and ``metrics()``;
writers call ``submit(cmd)``, which validates (typed errors at once) and queues. EStop is
applied at once when no background thread runs. Exceptions inside a loop become FAULT with a
safe stop and a message in ``snapshot().errors``; the scheduler keeps running.
"""
from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Any

from cyboracket_console.params import DEFAULT_REGISTRY, ParamRegistry
from cyboracket_console.runtime import commands as C
from cyboracket_console.runtime.backends import RobotBackend
from cyboracket_console.runtime.faults import FaultInjector
from cyboracket_console.runtime.metrics import MetricsTracker
from cyboracket_console.runtime.recording import SessionRecorder
from cyboracket_console.runtime.scheduler import Scheduler
from cyboracket_console.runtime.session import RuntimeCommandError, Session
from cyboracket_console.runtime.snapshot import LoopMetrics, SessionState, Snapshot
from cyboracket_console.runtime.snapshot_builder import RuntimeView, SnapshotBuilder
from cyboracket_console.runtime.steps import LoopSteps
from cyboracket_console.runtime.watchdog import Watchdog
from pipeline.config import PipelineConfig
from pipeline.core import PipelineCore
from pipeline.planning.swing import SwingPhase

log = logging.getLogger(__name__)


class Runtime:
    """Owns backend, pipeline core, recorder and watchdog, and wires scheduler, session and steps.

    core: the PipelineCore to run (tests inject one with a scripted front end); None builds the one
    every entry point builds, ``PipelineCore(config, reach)``, whose front end perceives RGB-D frames.
    ``submit`` returns a CommandTicket with the runtime's verdict on the command. replan_off_loop: in
    real time, plan on the PlanWorker (False: plan inside the tick, as lockstep does; for the
    benchmark's before/after). The attributes
    below (backend, core, config, ...) are the scheduler thread's: read them from other threads
    only through ``snapshot()``.
    """

    def __init__(self, backend: RobotBackend, config: PipelineConfig | None = None, *, reach=None,
                 registry: ParamRegistry = DEFAULT_REGISTRY, realtime: bool = False, record_path: str | Path | None = None,
                 faults: FaultInjector | None = None, image_record_hz: float = 5.0,
                 robot_record_hz: float = 50.0, backend_factory=None, core: PipelineCore | None = None,
                 replan_off_loop: bool = True) -> None:  # fmt: skip
        self.backend = backend
        # backend_factory(SwitchBackend) -> RobotBackend builds a replacement; without one the
        # backend is fixed for the runtime's life and SwitchBackend is refused.
        self.backend_factory = backend_factory
        self.config = config or (core.config if core is not None else PipelineConfig())
        self.registry = registry
        self.faults = faults or FaultInjector()
        if core is None:
            # The one core every entry point builds; it owns the perception front end of RGB-D frames.
            if reach is None:
                from pipeline.core import racket_reach_region

                reach = racket_reach_region(backend.kinematics)
            core = PipelineCore(self.config, reach)
        elif core.config is not self.config:
            core.set_config(self.config)
        self.core = core
        self.prepare_frontend(backend)
        self.watchdog = Watchdog(self.config.watchdog)
        loops = self.config.loops
        self.tracker = MetricsTracker({"perception": self.config.camera.rate_hz, "planning": loops.planning_hz,
                                       "command": loops.command_hz}, loops.metrics_window_s)  # fmt: skip
        self.recorder = SessionRecorder(record_path, metadata={"backend": backend.name}) if record_path else None
        self.realtime = realtime
        self.builder = SnapshotBuilder()
        self.session = Session(self)
        self.steps = LoopSteps(self, image_record_hz=image_record_hz, robot_record_hz=robot_record_hz,
                               replan_off_loop=replan_off_loop)  # fmt: skip
        self.scheduler = Scheduler(self, {"planning": 1.0 / loops.planning_hz, "command": 1.0 / loops.command_hz,
                                          "snapshot": 1.0 / loops.snapshot_hz})  # fmt: skip
        self._snapshot_lock = threading.Lock()
        self._snapshot = self.builder.build(self.view())
        self._closed = False
        self.session_event("created", f"backend {backend.name}")

    # ================================================================ public API (any thread)
    def submit(self, cmd: Any) -> C.CommandTicket:
        """Queue a command and return its ticket at once (``ticket.wait(timeout_s)`` for the verdict).

        Raises ParamError / RuntimeCommandError for commands refused at once: invalid ones, Start
        while the e-stop is latched or without a fresh robot state, a launch beyond the queue bound.
        """
        self.session.check(cmd)
        if isinstance(cmd, C.EStop):
            self.session.estop_latched = True  # visible to the next submit at once
        ticket = C.CommandTicket(cmd)
        self.session.queue.put((cmd, ticket))
        if isinstance(cmd, C.EStop) and not self.background_running:
            with self.scheduler.lock:
                self.session.drain_commands()
        return ticket

    def snapshot(self) -> Snapshot:
        with self._snapshot_lock:
            return self._snapshot

    def metrics(self) -> LoopMetrics:
        return self.snapshot().metrics

    @property
    def state(self) -> SessionState:
        return self.session.state

    @property
    def errors(self) -> tuple[str, ...]:
        return tuple(self.session.errors)

    @property
    def background_running(self) -> bool:
        return self.scheduler.background_running

    def session_event(self, event: str, detail: str = "") -> None:
        """Record a session event (``/session``) with the current state."""
        self.session.session_event(event, detail)

    # ================================================================ lockstep
    def run_for(self, duration_s: float) -> None:
        """Lockstep: run the loops deterministically over duration_s of backend time (no waiting)."""
        if self.background_running:
            raise RuntimeCommandError("run_for is for lockstep use; the background scheduler is running")
        self.scheduler.run_for(duration_s)

    def run_until(self, predicate, timeout_s: float, chunk_s: float = 0.1) -> bool:
        """Lockstep: run in chunks until predicate(runtime) is true or timeout_s of backend time passed."""
        t_end = self.backend.now_s() + timeout_s
        while self.backend.now_s() < t_end:
            if predicate(self):
                return True
            self.run_for(min(chunk_s, t_end - self.backend.now_s()))
        return bool(predicate(self))

    # ================================================================ real time
    def start_background(self) -> None:
        """Run the scheduler on a background thread (paced to wall time when ``realtime``)."""
        self.scheduler.start_background()

    def stop_background(self, timeout_s: float = 5.0) -> None:
        self.scheduler.stop_background(timeout_s)
        self.steps.plan_worker.invalidate()  # lockstep from here: a plan in flight is not handed over

    # ================================================================ wiring for the parts (scheduler thread)
    def prepare_frontend(self, backend: RobotBackend) -> None:
        """Build the core's front end (detector weights) now when the backend delivers RGB-D frames: loading
        it inside the perception loop would stall the command loop for seconds on the first frame."""
        if getattr(backend, "delivers_frames", False):
            _ = self.core.frontend

    def view(self) -> RuntimeView:
        """The frozen view the SnapshotBuilder reads (taken on the scheduler thread)."""
        core = self.core
        return RuntimeView(
            t_s=self.backend.now_s(), state=self.session.state, backend_name=self.backend.name, realtime=self.realtime,
            robot=self.steps.robot, estimate=core.filter.estimate(), last_plan=core.last_plan,
            fallback=core.planner.fallback, last_command=core.last_command, swing_phase=core.swing.phase.name,
            hit_height_m=float(self.config.prediction.hit_height_m), metrics=self.tracker.metrics(),
            params=self.registry.values(self.config), errors=tuple(self.session.errors),
            recording_path=None if self.recorder is None else str(self.recorder.path),
            footsteps=self.backend.footsteps() if hasattr(self.backend, "footsteps") else None,
        )  # fmt: skip

    def publish_snapshot(self) -> None:
        snap = self.builder.build(self.view())
        with self._snapshot_lock:
            self._snapshot = snap

    # ================================================================ lifecycle
    def close(self) -> None:
        """Safe-stop if running, stop the threads, close the recording and the backend; idempotent."""
        if self._closed:
            return
        self.stop_background()
        self.steps.plan_worker.close()
        with self.scheduler.lock:
            if self.session.state in (SessionState.RUNNING, SessionState.PAUSED):
                self.session.safe_stop(SessionState.STOPPED, "closed")
            self.session_event("closed")
            self._closed = True
            if self.recorder is not None:
                self.recorder.close()
            self.backend.close()

    def __enter__(self) -> Runtime:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["Runtime", "RuntimeCommandError", "SwingPhase"]
