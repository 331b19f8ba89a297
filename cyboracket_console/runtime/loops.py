"""The runtime: one owner of pipeline state running the paper's three loops (V-B) on one scheduler.

Scheduling: a single scheduler (the caller's thread in lockstep, one background thread in
real time) runs the loops at their due times on the backend clock, in a fixed order per tick:
perception (every tick, does work only when frames arrived, so it runs at the camera rate),
planning (``loops.planning_hz``), command (``loops.command_hz``), snapshot (``snapshot_hz``).
Lockstep (``run_for``) steps the simulation to each due time without waiting: deterministic
and as fast as the CPU allows. Real time (``start_background``) paces the same ticks to the
wall clock (simulation time follows wall time; on the robot the clock is time.monotonic()).

Readers call ``snapshot()`` (an immutable Snapshot swapped by reference) and ``metrics()``;
writers call ``submit(cmd)``, which validates (typed errors at once) and queues. EStop is
applied at once when no background thread runs. Exceptions inside a loop become FAULT with a
safe stop and a message in ``snapshot().errors``; the scheduler keeps running.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import queue
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from cyboracket_console.params import DEFAULT_REGISTRY, ParamError, ParamRegistry
from cyboracket_console.runtime import commands as C
from cyboracket_console.runtime import payloads as P
from cyboracket_console.runtime.backends import BackendError, RobotBackend, RobotSample
from cyboracket_console.runtime.faults import FaultInjector
from cyboracket_console.runtime.metrics import MetricsTracker
from pipeline.core import PipelineCore
from cyboracket_console.runtime.recording import SessionRecorder
from cyboracket_console.runtime.snapshot import LoopMetrics, SessionState, Snapshot
from cyboracket_console.runtime.snapshot_builder import SnapshotBuilder
from cyboracket_console.runtime.watchdog import Watchdog
from pipeline.config import PipelineConfig
from pipeline.planning.swing import SwingPhase
from pipeline.sonic.state import RateLimitedLog

log = logging.getLogger(__name__)

_COMMAND_TYPES = (C.Start, C.Stop, C.Pause, C.Resume, C.EStop, C.ClearEStop, C.SetParams, C.ResetParams, C.Launch,
                  C.SetTimeMode, C.SwitchBackend)  # fmt: skip


class RuntimeCommandError(ValueError):
    """A command the runtime refuses at submit time (wrong type, wrong backend, e-stop latched)."""


class Runtime:
    """Owns backend, pipeline, recorder and watchdog; see the module docstring for the threading model.

    core: the PipelineCore to run (tests inject one with a scripted front end); None builds the one
    every entry point builds, ``PipelineCore(config, reach)``, whose front end perceives RGB-D frames.
    ``submit`` returns a CommandTicket with the runtime's verdict on the command.
    """

    def __init__(self, backend: RobotBackend, config: PipelineConfig | None = None, *, reach=None,
                 registry: ParamRegistry = DEFAULT_REGISTRY, realtime: bool = False, record_path: str | Path | None = None,
                 faults: FaultInjector | None = None, image_record_hz: float = 5.0,
                 robot_record_hz: float = 50.0, backend_factory=None, core: PipelineCore | None = None) -> None:  # fmt: skip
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
        self._prepare_frontend(backend)
        self.watchdog = Watchdog(self.config.watchdog)
        loops = self.config.loops
        self._periods = {"planning": 1.0 / loops.planning_hz, "command": 1.0 / loops.command_hz,
                         "snapshot": 1.0 / loops.snapshot_hz}  # fmt: skip
        self.tracker = MetricsTracker({"perception": self.config.camera.rate_hz, "planning": loops.planning_hz,
                                       "command": loops.command_hz}, loops.metrics_window_s)  # fmt: skip
        self.recorder = SessionRecorder(record_path, metadata={"backend": backend.name}) if record_path else None
        self._record_periods = {"image": 1.0 / image_record_hz, "robot": 1.0 / robot_record_hz, "metrics": 1.0}
        self._next_record = {k: -math.inf for k in self._record_periods}
        self.state = SessionState.IDLE
        self.realtime = realtime
        self._queue: queue.Queue = queue.Queue()
        self._errors: deque[str] = deque(maxlen=20)
        self._log_publish_error = RateLimitedLog(log)
        # A loop that fails every tick is one fault, not 100 tracebacks a second in the log.
        self._loop_error_log = {name: RateLimitedLog(log, level=logging.ERROR) for name in ("perception", "planning",
                                                                                           "command")}  # fmt: skip
        self._estop_latched = False
        self._last_fault_reason: str | None = None
        self._robot: RobotSample | None = None
        self._robot_t_s = -math.inf
        self._last_publish_s = -math.inf
        self._pending_latency: list[tuple[float, float]] = []  # (arrival on clock, perf_counter at poll)
        self.builder = SnapshotBuilder(self)
        self._snapshot = self.builder.build()
        self._snapshot_lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop_thread = threading.Event()
        self._lock = threading.RLock()  # held by whoever runs the scheduler
        t = backend.now_s()
        self._due = {name: t for name in self._periods}
        self._closed = False
        self._wall0 = time.perf_counter()
        self._clock0 = t
        self.session_event("created", f"backend {backend.name}")

    # ================================================================ public API (any thread)
    def submit(self, cmd: Any) -> C.CommandTicket:
        """Queue a command and return its ticket at once (``ticket.wait(timeout_s)`` for the verdict).

        Raises ParamError / RuntimeCommandError for commands refused at once: invalid ones, Start
        while the e-stop is latched or without a fresh robot state, a launch beyond the queue bound.
        """
        if not isinstance(cmd, _COMMAND_TYPES):
            raise RuntimeCommandError(f"not a runtime command: {cmd!r}; commands: {', '.join(t.__name__ for t in _COMMAND_TYPES)}")
        if isinstance(cmd, C.SetParams):
            self.registry.apply(self.config, cmd.values)  # raises ParamError
        elif isinstance(cmd, (C.Launch, C.SetTimeMode)) and not self.backend.simulated:
            raise RuntimeCommandError(f"{type(cmd).__name__} needs the simulation backend, not {self.backend.name!r}")
        elif isinstance(cmd, C.Launch):
            self._check_launch(cmd)
            self._check_launch_room(cmd.count)
        elif isinstance(cmd, C.SwitchBackend) and self.backend_factory is None:
            raise RuntimeCommandError("this runtime was built without a backend factory: restart with --backend")
        elif isinstance(cmd, C.Start):
            if self._estop_latched:
                raise RuntimeCommandError("e-stop is latched: submit ClearEStop before Start")
            if self._queue.empty():  # queued commands (a backend switch) may change the answer: then it is the verdict's
                self._check_robot_state_fresh()
        if isinstance(cmd, C.EStop):
            self._estop_latched = True  # visible to the next submit at once
        ticket = C.CommandTicket(cmd)
        self._queue.put((cmd, ticket))
        if isinstance(cmd, C.EStop) and not self.background_running:
            with self._lock:
                self._drain_commands()
        return ticket

    def snapshot(self) -> Snapshot:
        with self._snapshot_lock:
            return self._snapshot

    def metrics(self) -> LoopMetrics:
        return self.snapshot().metrics

    @property
    def background_running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # ================================================================ lockstep
    def run_for(self, duration_s: float) -> None:
        """Lockstep: run the loops deterministically over duration_s of backend time (no waiting)."""
        if self.background_running:
            raise RuntimeCommandError("run_for is for lockstep use; the background scheduler is running")
        with self._lock:
            self._drain_commands()
            backend = self.backend
            t_end = backend.now_s() + duration_s
            wall0 = time.perf_counter()
            t0 = backend.now_s()
            while True:
                self._drain_commands()
                if self.backend is not backend:
                    return  # a backend switch ends this run: its duration was on the old clock
                if self.state == SessionState.PAUSED and self.backend.simulated:
                    break
                t_next = min(self._due.values())
                if t_next > t_end + 1e-9:
                    break
                self._tick(t_next)
            wall = time.perf_counter() - wall0
            if wall > 0:
                self.tracker.real_time_factor = (self.backend.now_s() - t0) / wall
            self._publish_snapshot()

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
        if self.background_running:
            return
        self._stop_thread.clear()
        self._thread = threading.Thread(target=self._background, name="cyboracket-runtime", daemon=True)
        self._thread.start()

    def stop_background(self, timeout_s: float = 5.0) -> None:
        self._stop_thread.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                log.error("runtime thread did not stop within %.1f s", timeout_s)
        self._thread = None

    def _background(self) -> None:
        wall0, clock0 = time.perf_counter(), self.backend.now_s()
        paced_backend = self.backend
        while not self._stop_thread.is_set():
            try:
                with self._lock:
                    self._drain_commands()
                    if self.backend is not paced_backend:  # switched: pace against the new clock
                        paced_backend = self.backend
                        wall0, clock0 = time.perf_counter(), self.backend.now_s()
                    if self.state == SessionState.PAUSED and self.backend.simulated:
                        wall0, clock0 = time.perf_counter(), self.backend.now_s()
                        self._publish_snapshot()
                        t_next = None
                    else:
                        t_next = min(self._due.values())
                if t_next is None:
                    self._stop_thread.wait(0.02)
                    continue
                if self.realtime:
                    if self.backend.simulated:
                        delay = (t_next - clock0) - (time.perf_counter() - wall0)
                    else:
                        delay = t_next - self.backend.now_s()
                    if delay > 0 and self._stop_thread.wait(min(delay, 0.05)):
                        break
                    if delay > 0.05:
                        continue
                    if delay < -0.25:  # fell far behind (loaded machine): do not burst to catch up
                        wall0, clock0 = time.perf_counter(), t_next
                else:
                    wall0, clock0 = time.perf_counter(), t_next
                with self._lock:
                    if not self.backend.simulated:
                        t_next = max(t_next, self.backend.now_s())
                    self._tick(t_next)
                    elapsed = time.perf_counter() - self._wall0
                    if elapsed > 0:
                        self.tracker.real_time_factor = (self.backend.now_s() - self._clock0) / elapsed
            except Exception as exc:  # noqa: BLE001  (never a silent thread death)
                log.exception("runtime scheduler error")
                self._fault(f"scheduler: {exc!r}")

    # ================================================================ scheduler tick
    def _tick(self, t: float) -> None:
        self.backend.advance_to(t)
        self._run_loop("perception", t, self._perception)
        for name in ("planning", "command"):
            if self._due[name] <= t + 1e-9:
                self._due[name] = _next_due(self._due[name], self._periods[name], t)
                if name == "command":
                    self._run_step("robot state", t, self._robot_step)
                self._run_loop(name, t, getattr(self, f"_{name}"))
        self._handle_backend_events()
        if self._due["snapshot"] <= t + 1e-9:
            self._due["snapshot"] = _next_due(self._due["snapshot"], self._periods["snapshot"], t)
            self._publish_snapshot()

    def _run_step(self, name: str, t: float, body) -> None:
        """A tick step without a loop clock of its own; an error is a fault like a loop's."""
        try:
            body(t)
        except Exception as exc:  # noqa: BLE001
            self.tracker.count(f"{name.replace(' ', '_')}_errors")
            self._fault(f"{name}: {exc!r}")

    def _run_loop(self, name: str, t: float, body) -> None:
        t0 = time.perf_counter()
        try:
            did_work = body(t)
        except Exception as exc:  # noqa: BLE001  (a loop error is a fault, shown and recorded)
            if self._loop_error_log[name](f"{name} loop failed: %r", exc):
                log.debug("%s loop traceback", name, exc_info=True)
            self.tracker.count(f"{name}_errors")
            self._fault(f"{name} loop: {exc!r}")
            return
        if did_work is not False:
            paced = self.realtime and self.background_running  # wall-clock pacing only then
            self.tracker.loops[name].tick(t, time.perf_counter() - t0, t0 if paced else None)

    # ================================================================ the three loops
    def _perception(self, t: float) -> bool:
        self.faults.raise_in("perception")
        samples = self.faults.camera(self.backend.poll_camera())
        if not samples:
            return False
        t_poll = time.perf_counter()
        for s in samples:
            self.watchdog.frame_arrived(s.t_arrival_s)
            self.tracker.count("frames")
            if s.frame is not None:
                if s.T_world_camera is None or not np.all(np.isfinite(s.T_world_camera)):
                    # No robot state yet (or an unusable one): the camera's pose is unknown, never guessed.
                    self.tracker.count("frames_dropped_no_camera_pose")
                    self.builder.note_camera(s, None)
                    continue
                frame_step = self.core.perceive_frame(s.t_s, s.frame, s.T_world_camera)
                self.builder.note_camera(s, frame_step.perception)
                meas, step = frame_step.measurement, frame_step.filter_step
            else:
                self.builder.note_camera(s, None)
                meas, step = s.measurement, None
                if meas is not None and np.all(np.isfinite(meas[0])) and np.all(np.isfinite(meas[1])):
                    step = self.core.perceive(s.t_s, *meas)
            if meas is None:
                self.tracker.count("frames_without_measurement")
                continue
            p, R = meas
            if step is None:  # a non-finite measurement: the filter never saw it
                self.tracker.count("measurements_dropped_nonfinite")
                self._record("/perception/detection", t, P.dropped_detection_payload(s.frame_id, "non-finite"))
                continue
            self.tracker.count(f"ekf_{step.reason}")
            self.builder.note_measurement(p, step)
            self._pending_latency.append((s.t_arrival_s, t_poll))
            self._record("/perception/detection", t, P.detection_payload(s.frame_id, p, R, step.reason, s.t_s))
            self._record("/ekf/state", t, P.ekf_payload(step))
            if s.frame is not None and self.recorder is not None and t >= self._next_record["image"]:
                self._next_record["image"] = t + self._record_periods["image"]
                self.recorder.write_image(t, s.frame.rgb[::2, ::2])
        return True

    def _planning(self, t: float) -> None:
        self.faults.raise_in("planning")
        robot = self._robot
        if robot is None:
            return
        verdict = self.watchdog.check(t, 0.0, 0.0, None)
        reason = verdict.camera_reason if self.state == SessionState.RUNNING else None
        if reason is not None:
            self.tracker.count("plans_invalidated_camera_stale")
        cycle = self.core.plan(t, robot.T_world_pelvis, invalid_reason=reason)
        pred, exp = cycle.prediction, cycle.export
        if pred is not None:
            self._record("/prediction", t, P.prediction_payload(pred, exp))
        self._record("/plan", t, P.plan_payload(cycle.plan, self.core.planner.fallback))

    def _robot_step(self, t: float) -> None:
        """The tick's robot-state step (at the command rate, before the command loop): the newest state
        from the backend, unless the link is down, and its recording."""
        if not self.faults.link_down():
            robot = self.backend.robot_state()
            if robot is not None:
                self._robot, self._robot_t_s = robot, t if self.backend.simulated else robot.t_s
        if self._robot is not None and t >= self._next_record["robot"]:
            self._next_record["robot"] = t + self._record_periods["robot"]
            self._record("/robot/state", t, P.robot_payload(self._robot))

    def _command(self, t: float) -> None:
        self.faults.raise_in("command")
        if t >= self._next_record["metrics"]:
            self._next_record["metrics"] = t + self._record_periods["metrics"]
            self._record("/metrics", t, P.metrics_payload(self.tracker.metrics()))
        if self.state not in (SessionState.RUNNING, SessionState.PAUSED) or self._robot is None:
            return
        link = self.backend.link_status()
        state_age = t - self._robot_t_s
        publish_age = t - self._last_publish_s
        verdict = self.watchdog.check(t, state_age, publish_age, link.error)
        stale_limit = self.config.watchdog.state_stale_s
        if verdict.fault is None and not state_age <= stale_limit:
            # The grace period covers the SONIC link coming up, never motion from an old pose.
            verdict = dataclasses.replace(verdict, fault=f"robot state stale: {state_age:.2f} s > {stale_limit:.2f} s")
        if verdict.fault is not None:
            self._fault(verdict.fault)
            return
        if self.state == SessionState.PAUSED:
            if not self.backend.simulated:
                self._publish(t, self.builder.hold_message(), frame_linked=False)
            return
        cycle = self.core.command(t, self._robot.T_world_pelvis)
        for ev in cycle.events:
            self.builder.note_swing_event(ev)
            self._record("/swing/events", ev.t_s, P.swing_event_payload(ev))
        self.backend.note_pipeline(self.core.plan_valid(), cycle.status.phase.is_swinging)
        self._publish(t, cycle.message, frame_linked=True)

    def _publish(self, t: float, message, frame_linked: bool) -> None:
        try:
            if self.faults.link_down():
                raise BackendError("SONIC link lost (injected)")
            self.backend.publish(message)
        except BackendError as exc:
            self.tracker.count("publish_errors")
            self._log_publish_error("planner message not published: %s", exc)
            return
        self._last_publish_s = t
        self.tracker.count("published")
        latency_ms = None
        if frame_linked and self._pending_latency:
            now_perf = time.perf_counter()
            for t_arrival, t_poll in self._pending_latency:
                self.tracker.latency_ms.append((t - t_arrival) * 1e3 + (now_perf - t_poll) * 1e3 * (not self.backend.simulated))
                self.tracker.compute_latency_ms.append((now_perf - t_poll) * 1e3)
            latency_ms = self.tracker.latency_ms[-1]
            self._pending_latency.clear()
        self._record("/sonic/planner", t, P.planner_payload(message, latency_ms))

    # ================================================================ commands and state
    def _drain_commands(self) -> None:
        while True:
            try:
                cmd, ticket = self._queue.get_nowait()
            except queue.Empty:
                return
            try:
                self._apply(cmd)
            except (ParamError, RuntimeCommandError, BackendError, ValueError) as exc:
                self._error(f"{type(cmd).__name__} failed: {exc}")
                ticket.resolve(False, str(exc))
            except Exception as exc:  # noqa: BLE001  (a command must not kill the scheduler; the verdict says why)
                log.exception("%s failed", type(cmd).__name__)
                self._error(f"{type(cmd).__name__} failed: {exc!r}")
                ticket.resolve(False, repr(exc))
            else:
                ticket.resolve(True, f"state {self.state.value}")

    def _apply(self, cmd) -> None:
        """Apply one command on the loop thread through the command-type -> handler table."""
        self._HANDLERS[type(cmd)](self, cmd)

    def _on_estop(self, cmd: C.EStop) -> None:
        self._estop_latched = True
        self._safe_stop(SessionState.ESTOPPED, f"e-stop: {cmd.reason}", estop=True)

    def _on_clear_estop(self, cmd: C.ClearEStop) -> None:
        if self.state == SessionState.ESTOPPED:
            self._estop_latched = False
            self.core.swing.step(self.backend.now_s(), None, self.builder.base_pose(), estop=False)
            self._set_state(SessionState.STOPPED, "e-stop cleared")

    def _on_start(self, cmd: C.Start) -> None:
        if self._estop_latched:
            raise RuntimeCommandError("e-stop is latched: ClearEStop first")
        self._check_robot_state_fresh()
        t = self.backend.now_s()
        self.core.reset()
        self.backend.start()
        self.watchdog.arm(t)
        self._last_publish_s = t
        self._set_state(SessionState.RUNNING, "start")

    def _on_stop(self, cmd: C.Stop) -> None:
        self._clear_launches()
        if self.state in (SessionState.RUNNING, SessionState.PAUSED):
            self._safe_stop(SessionState.STOPPED, f"stop: {cmd.reason}")

    def _on_pause(self, cmd: C.Pause) -> None:
        if self.state == SessionState.RUNNING:
            self._set_state(SessionState.PAUSED, "pause")

    def _on_resume(self, cmd: C.Resume) -> None:
        if self.state == SessionState.PAUSED:
            self.watchdog.arm(self.backend.now_s())
            self._set_state(SessionState.RUNNING, "resume")

    def _on_set_params(self, cmd: C.SetParams) -> None:
        self._set_config(self.registry.apply(self.config, cmd.values), cmd.values, "set")

    def _on_reset_params(self, cmd: C.ResetParams) -> None:
        defaults = self.registry.defaults()
        self._set_config(self.registry.apply(self.config, defaults), defaults, "reset")

    def _on_set_time_mode(self, cmd: C.SetTimeMode) -> None:
        self.realtime = bool(cmd.realtime)
        for clock in self.tracker.loops.values():
            clock.clear()  # jitter switches between wall and runtime clock
        self.session_event("time_mode", "realtime" if self.realtime else "lockstep")

    def _switch_backend(self, cmd: C.SwitchBackend) -> None:
        """Safe-stop, then swap backends and go IDLE; the outcome is a session event (and an error if it failed).

        g1 -> g1 closes the old backend first: its bridge holds the planner port and its camera
        the device, so the new one could not bind beside it. If the new one then fails, the old
        one is reopened with its own settings (or, failing that, the simulation), and the error
        says so. Otherwise the new one is built first and the old one stays if that fails.
        """
        if self.state in (SessionState.RUNNING, SessionState.PAUSED):
            self._safe_stop(SessionState.STOPPED, f"switching backend to {cmd.kind}")
        old = self.backend
        close_first = cmd.kind == "g1" and not old.simulated
        if close_first:
            self._close_backend(old)
        try:
            new = self.backend_factory(cmd)
        except Exception as exc:  # noqa: BLE001  (a bad host or a missing camera keeps a working backend)
            reason = f"cannot switch to {cmd.kind}: {exc}"
            if close_first:
                restored, how = self._reopen_after_failed_switch(old)
                self._install_backend(restored, old.name)
                reason += f"; {how}"
            self.session_event("backend_switch_failed", reason)
            raise RuntimeCommandError(reason) from exc
        if not close_first:
            self._close_backend(old)
        self._install_backend(new, old.name)

    def _close_backend(self, backend: RobotBackend) -> None:
        try:
            backend.close()
        except Exception as exc:  # noqa: BLE001
            self._errors.append(f"closing the {backend.name} backend: {exc!r}")

    def _reopen_after_failed_switch(self, old: RobotBackend) -> tuple[RobotBackend, str]:
        """After the old g1 backend was closed for a switch that failed: reopen it, else the simulation."""
        cfg = getattr(old, "config", None)
        try:
            again = C.SwitchBackend(kind="g1", sonic_host=cfg.sonic_host, planner_port=cfg.planner_port,
                                    state_port=cfg.state_port, camera=cfg.camera)  # fmt: skip
            return self.backend_factory(again), (f"the previous g1 backend (planner port {cfg.planner_port}, "
                                                 f"state port {cfg.state_port}) was reopened")  # fmt: skip
        except Exception as exc:  # noqa: BLE001
            log.error("reopening the previous g1 backend failed: %r", exc)
            return self.backend_factory(C.SwitchBackend(kind="sim")), f"reopening the previous g1 backend failed " \
                                                                       f"({exc!r}): running on the simulation"

    def _prepare_frontend(self, backend: RobotBackend) -> None:
        """Build the core's front end (detector weights) now when the backend delivers RGB-D frames: loading
        it inside the perception loop would stall the command loop for seconds on the first frame."""
        if getattr(backend, "delivers_frames", False):
            _ = self.core.frontend

    def _install_backend(self, new: RobotBackend, old_name: str) -> None:
        self._prepare_frontend(new)
        self.backend = new
        t = new.now_s()
        self._due = {name: t for name in self._periods}
        self._clock0, self._wall0 = t, time.perf_counter()
        self._robot, self._robot_t_s, self._last_publish_s = None, -math.inf, -math.inf
        self._pending_latency.clear()
        for clock in self.tracker.loops.values():
            clock.clear()
        self.core.reset()
        self.watchdog.disarm()
        if not new.simulated:
            self.realtime = True  # a robot runs on its own clock
        self.session_event("backend", f"{old_name} -> {new.name}")
        self._set_state(SessionState.IDLE, f"backend {new.name}")

    def _set_config(self, config: PipelineConfig, values: dict, source: str) -> None:
        self.config = config
        self.core.set_config(config)
        self.watchdog.config = config.watchdog
        self._record("/params", self.backend.now_s(), {"values": values, "source": source})

    def _check_robot_state_fresh(self) -> None:
        """Start needs a robot state fresher than the stale limit (a real robot's link must be up)."""
        if self.backend.simulated:
            return
        limit = self.config.watchdog.state_stale_s
        age = self.backend.link_status().state_age_s
        if not age <= limit:
            shown = "none received" if not math.isfinite(age) else f"the newest is {age:.2f} s old"
            raise RuntimeCommandError(f"no fresh robot state ({shown}; the limit is {limit:.2f} s): "
                                      "check SONIC's g1_debug stream before Start")  # fmt: skip

    def _check_launch_room(self, count: int) -> None:
        queued, limit = getattr(self.backend, "queued_launches", 0), getattr(self.backend, "max_queued_launches", None)
        if limit is not None and queued + count > limit:
            raise RuntimeCommandError(f"launch queue full: {queued} queued, {count} more would pass the bound of "
                                      f"{limit}; wait, or Stop to clear it")  # fmt: skip

    def _check_launch(self, cmd: C.Launch) -> None:
        try:
            self.backend.check_launch(cmd)  # the ball machine (SimBackend) knows what it can launch
        except BackendError as exc:
            raise RuntimeCommandError(str(exc)) from None

    def _launch(self, cmd: C.Launch) -> None:
        launches = self.backend.launches_for(cmd)
        self._check_launch_room(len(launches))  # the queue may have filled since submit
        self.backend.queue_launches(launches, interval_s=cmd.interval_s)

    def _clear_launches(self) -> None:
        clear = getattr(self.backend, "clear_launches", None)
        if clear is None:
            return
        try:
            dropped = clear()
        except Exception as exc:  # noqa: BLE001  (a stop must not depend on the ball machine)
            self._errors.append(f"clearing the launch queue: {exc!r}")
            return
        if dropped:
            self.session_event("launches_cleared", f"{dropped} queued launch(es) dropped")

    def _handle_backend_events(self) -> None:
        for ev in self.backend.poll_events():
            kind = ev.get("event")
            if kind == "launch":
                self.core.reset()  # a new ball: the last one's track, plans and swing are history
                self._pending_latency.clear()
                self.session_event("launch", f"trial {ev['index']}")
            elif kind == "fall":  # the sonic executor's fall monitor: ZMP outside the support polygon too long
                self.session_event("fall", f"robot fell at t = {ev['t_s']:.2f} s (ZMP outside the support polygon)")
            elif kind == "outcome":
                self.builder.note_outcome(ev)
                self._record("/trials", ev["t_s"], P.trial_payload(ev))

    def _safe_stop(self, state: SessionState, reason: str, *, estop: bool = False) -> None:
        """Never raises: the backend's hold + stop is attempted whatever else fails, then the state changes."""
        self.state = state  # first: the command loop publishes nothing more from here on
        try:
            t = self.backend.now_s()
        except Exception:  # noqa: BLE001
            t = self._robot_t_s
        for step, action in (("backend safe stop", self.backend.safe_stop),
                             ("swing e-stop", lambda: self.core.swing.step(t, None, self.builder.base_pose(), estop=True)),
                             ("launch queue", self._clear_launches),
                             ("pipeline note", lambda: self.backend.note_pipeline(False, False))):  # fmt: skip
            try:
                action()
            except Exception as exc:  # noqa: BLE001  (each step is independent of the others)
                self._errors.append(f"safe stop: {step} failed: {exc!r}")
                log.error("safe stop: %s failed: %r", step, exc)
        self.watchdog.disarm()
        self._set_state(state, reason)

    def _fault(self, reason: str) -> None:
        self.tracker.count("faults")
        stopped = self.state not in (SessionState.RUNNING, SessionState.PAUSED)
        if stopped and reason == self._last_fault_reason:
            self.tracker.count("faults_repeated")  # already safe-stopped for this: count, do not flood the log
            return
        self._last_fault_reason = reason
        self._error(reason)
        if self.state in (SessionState.RUNNING, SessionState.PAUSED):
            self._safe_stop(SessionState.FAULT, f"fault: {reason}")
        elif self.state != SessionState.ESTOPPED:
            self._set_state(SessionState.FAULT, f"fault: {reason}")

    def _error(self, message: str) -> None:
        log.error("%s", message)
        self._errors.append(f"t={self.backend.now_s():.3f}s {message}")
        self._publish_snapshot()

    def _set_state(self, state: SessionState, detail: str) -> None:
        self.state = state
        self.session_event("state", detail)
        self._publish_snapshot()

    def session_event(self, event: str, detail: str = "") -> None:
        self._record("/session", self.backend.now_s(), P.session_payload(event, self.state.value, detail))

    def _record(self, topic: str, t: float, payload: dict) -> None:
        if self.recorder is None:
            return
        try:
            self.recorder.write(topic, t, payload)
        except Exception as exc:  # noqa: BLE001  (a recording problem must not stop the robot)
            self.recorder.writer_errors += 1
            if self.recorder.writer_errors == 1:
                log.exception("recording error on %s", topic)
                self._errors.append(f"recording error: {exc!r}")

    def _publish_snapshot(self) -> None:
        snap = self.builder.build()
        with self._snapshot_lock:
            self._snapshot = snap

    @property
    def errors(self) -> tuple[str, ...]:
        return tuple(self._errors)

    # ================================================================ lifecycle
    def close(self) -> None:
        """Safe-stop if running, stop the thread, close the recording and the backend; idempotent."""
        if self._closed:
            return
        self.stop_background()
        with self._lock:
            if self.state in (SessionState.RUNNING, SessionState.PAUSED):
                self._safe_stop(SessionState.STOPPED, "closed")
            self.session_event("closed")
            self._closed = True
            if self.recorder is not None:
                self.recorder.close()
            self.backend.close()

    def __enter__(self) -> Runtime:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


Runtime._HANDLERS = {
    C.EStop: Runtime._on_estop, C.ClearEStop: Runtime._on_clear_estop, C.Start: Runtime._on_start,
    C.Stop: Runtime._on_stop, C.Pause: Runtime._on_pause, C.Resume: Runtime._on_resume,
    C.SetParams: Runtime._on_set_params, C.ResetParams: Runtime._on_reset_params, C.Launch: Runtime._launch,
    C.SwitchBackend: Runtime._switch_backend, C.SetTimeMode: Runtime._on_set_time_mode,
}  # fmt: skip
assert set(Runtime._HANDLERS) == set(_COMMAND_TYPES), "every command type needs a handler"


def _next_due(due: float, period: float, now: float) -> float:
    """Next due time on the nominal grid after now (skips missed slots instead of bursting)."""
    nxt = due + period
    if nxt <= now + 1e-9:
        nxt = due + period * (math.floor((now - due) / period + 1e-9) + 1)
    return nxt


__all__ = ["Runtime", "RuntimeCommandError", "SwingPhase"]
