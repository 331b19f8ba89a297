"""The runtime's session: the command-type -> handler table, state transitions, safe stop, faults, backend switch.

Commands arrive on a queue (``submit`` validates them on the caller's thread) and are applied
here on the scheduler's thread, between ticks, under its lock. The session owns the state
(SessionState), the e-stop latch, the error lines and the recording of session events.
"""
from __future__ import annotations

import logging
import math
import queue
from collections import deque
from typing import TYPE_CHECKING, Any

from cyboracket_console.params import ParamError
from cyboracket_console.runtime import commands as C
from cyboracket_console.runtime import payloads as P
from cyboracket_console.runtime.backends import BackendError, RobotBackend
from cyboracket_console.runtime.snapshot import SessionState
from pipeline.config import PipelineConfig

if TYPE_CHECKING:
    from cyboracket_console.runtime.loops import Runtime

log = logging.getLogger(__name__)

COMMAND_TYPES = (C.Start, C.Stop, C.Pause, C.Resume, C.EStop, C.ClearEStop, C.SetParams, C.ResetParams, C.Launch,
                 C.SetTimeMode, C.SwitchBackend)  # fmt: skip


class RuntimeCommandError(ValueError):
    """A command the runtime refuses at submit time (wrong type, wrong backend, e-stop latched)."""


class Session:
    """State, commands and safe stop of one runtime; every method but ``submit``'s checks runs on the scheduler thread."""

    def __init__(self, rt: Runtime) -> None:
        self._rt = rt
        self.state = SessionState.IDLE
        self.queue: queue.Queue = queue.Queue()
        self.errors: deque[str] = deque(maxlen=20)
        self.estop_latched = False
        self._last_fault_reason: str | None = None
        self._handlers = {
            C.EStop: self._on_estop, C.ClearEStop: self._on_clear_estop, C.Start: self._on_start, C.Stop: self._on_stop,
            C.Pause: self._on_pause, C.Resume: self._on_resume, C.SetParams: self._on_set_params,
            C.ResetParams: self._on_reset_params, C.Launch: self._on_launch, C.SwitchBackend: self._on_switch_backend,
            C.SetTimeMode: self._on_set_time_mode,
        }  # fmt: skip
        assert set(self._handlers) == set(COMMAND_TYPES), "every command type needs a handler"

    # ================================================================ submit-time checks (any thread)
    def check(self, cmd: Any) -> None:
        """Refuse at once what cannot be applied: raises ParamError / RuntimeCommandError."""
        rt = self._rt
        if not isinstance(cmd, COMMAND_TYPES):
            raise RuntimeCommandError(f"not a runtime command: {cmd!r}; commands: {', '.join(t.__name__ for t in COMMAND_TYPES)}")
        if isinstance(cmd, C.SetParams):
            rt.registry.apply(rt.config, cmd.values)  # raises ParamError
        elif isinstance(cmd, (C.Launch, C.SetTimeMode)) and not rt.backend.simulated:
            raise RuntimeCommandError(f"{type(cmd).__name__} needs the simulation backend, not {rt.backend.name!r}")
        elif isinstance(cmd, C.Launch):
            try:
                rt.backend.check_launch(cmd)  # the ball machine (SimBackend) knows what it can launch
            except BackendError as exc:
                raise RuntimeCommandError(str(exc)) from None
            self.check_launch_room(cmd.count)
        elif isinstance(cmd, C.SwitchBackend) and rt.backend_factory is None:
            raise RuntimeCommandError("this runtime was built without a backend factory: restart with --backend")
        elif isinstance(cmd, C.Start):
            if self.estop_latched:
                raise RuntimeCommandError("e-stop is latched: submit ClearEStop before Start")
            if self.queue.empty():  # queued commands (a backend switch) may change the answer: then it is the verdict's
                self.check_robot_state_fresh()

    def check_robot_state_fresh(self) -> None:
        """Start needs a robot state fresher than the stale limit (a real robot's link must be up)."""
        rt = self._rt
        if rt.backend.simulated:
            return
        limit = rt.config.watchdog.state_stale_s
        age = rt.backend.link_status().state_age_s
        if not age <= limit:
            shown = "none received" if not math.isfinite(age) else f"the newest is {age:.2f} s old"
            raise RuntimeCommandError(f"no fresh robot state ({shown}; the limit is {limit:.2f} s): "
                                      "check SONIC's g1_debug stream before Start")  # fmt: skip

    def check_launch_room(self, count: int) -> None:
        backend = self._rt.backend
        queued, limit = getattr(backend, "queued_launches", 0), getattr(backend, "max_queued_launches", None)
        if limit is not None and queued + count > limit:
            raise RuntimeCommandError(f"launch queue full: {queued} queued, {count} more would pass the bound of "
                                      f"{limit}; wait, or Stop to clear it")  # fmt: skip

    # ================================================================ applying commands (scheduler thread)
    def drain_commands(self) -> None:
        while True:
            try:
                cmd, ticket = self.queue.get_nowait()
            except queue.Empty:
                return
            try:
                self._handlers[type(cmd)](cmd)
            except (ParamError, RuntimeCommandError, BackendError, ValueError) as exc:
                self.error(f"{type(cmd).__name__} failed: {exc}")
                ticket.resolve(False, str(exc))
            except Exception as exc:  # noqa: BLE001  (a command must not kill the scheduler; the verdict says why)
                log.exception("%s failed", type(cmd).__name__)
                self.error(f"{type(cmd).__name__} failed: {exc!r}")
                ticket.resolve(False, repr(exc))
            else:
                ticket.resolve(True, f"state {self.state.value}")

    def _on_estop(self, cmd: C.EStop) -> None:
        self.estop_latched = True
        self.safe_stop(SessionState.ESTOPPED, f"e-stop: {cmd.reason}")

    def _on_clear_estop(self, cmd: C.ClearEStop) -> None:
        rt = self._rt
        if self.state == SessionState.ESTOPPED:
            self.estop_latched = False
            rt.core.swing.step(rt.backend.now_s(), None, rt.steps.base_pose(), estop=False)
            self.set_state(SessionState.STOPPED, "e-stop cleared")

    def _on_start(self, cmd: C.Start) -> None:
        rt = self._rt
        if self.estop_latched:
            raise RuntimeCommandError("e-stop is latched: ClearEStop first")
        self.check_robot_state_fresh()
        t = rt.backend.now_s()
        rt.steps.reset_core()
        rt.backend.start()
        rt.watchdog.arm(t)
        rt.steps.last_publish_s = t
        self.set_state(SessionState.RUNNING, "start")

    def _on_stop(self, cmd: C.Stop) -> None:
        self._clear_launches()
        if self.state in (SessionState.RUNNING, SessionState.PAUSED):
            self.safe_stop(SessionState.STOPPED, f"stop: {cmd.reason}")

    def _on_pause(self, cmd: C.Pause) -> None:
        if self.state == SessionState.RUNNING:
            self.set_state(SessionState.PAUSED, "pause")

    def _on_resume(self, cmd: C.Resume) -> None:
        if self.state == SessionState.PAUSED:
            self._rt.watchdog.arm(self._rt.backend.now_s())
            self.set_state(SessionState.RUNNING, "resume")

    def _on_set_params(self, cmd: C.SetParams) -> None:
        rt = self._rt
        self._set_config(rt.registry.apply(rt.config, cmd.values), cmd.values, "set")

    def _on_reset_params(self, cmd: C.ResetParams) -> None:
        rt = self._rt
        defaults = rt.registry.defaults()
        self._set_config(rt.registry.apply(rt.config, defaults), defaults, "reset")

    def _set_config(self, config: PipelineConfig, values: dict, source: str) -> None:
        rt = self._rt
        rt.config = config
        rt.core.set_config(config)
        rt.steps.plan_worker.invalidate()  # a plan in flight was made with the old config
        rt.watchdog.config = config.watchdog
        self.record("/params", rt.backend.now_s(), {"values": values, "source": source})

    def _on_set_time_mode(self, cmd: C.SetTimeMode) -> None:
        rt = self._rt
        rt.realtime = bool(cmd.realtime)
        rt.tracker.clear_clocks()  # jitter switches between wall and runtime clock
        rt.steps.plan_worker.invalidate()  # lockstep plans synchronously from here on
        self.session_event("time_mode", "realtime" if rt.realtime else "lockstep")

    def _on_launch(self, cmd: C.Launch) -> None:
        backend = self._rt.backend
        launches = backend.launches_for(cmd)
        self.check_launch_room(len(launches))  # the queue may have filled since submit
        backend.queue_launches(launches, interval_s=cmd.interval_s)

    def _clear_launches(self) -> None:
        clear = getattr(self._rt.backend, "clear_launches", None)
        if clear is None:
            return
        try:
            dropped = clear()
        except Exception as exc:  # noqa: BLE001  (a stop must not depend on the ball machine)
            self.errors.append(f"clearing the launch queue: {exc!r}")
            return
        if dropped:
            self.session_event("launches_cleared", f"{dropped} queued launch(es) dropped")

    # ================================================================ backend switch
    def _on_switch_backend(self, cmd: C.SwitchBackend) -> None:
        """Safe-stop, then swap backends and go IDLE; the outcome is a session event (and an error if it failed).

        g1 -> g1 closes the old backend first: its bridge holds the planner port and its camera
        the device, so the new one could not bind beside it. If the new one then fails, the old
        one is reopened with its own settings (or, failing that, the simulation), and the error
        says so. Otherwise the new one is built first and the old one stays if that fails.
        """
        rt = self._rt
        if self.state in (SessionState.RUNNING, SessionState.PAUSED):
            self.safe_stop(SessionState.STOPPED, f"switching backend to {cmd.kind}")
        old = rt.backend
        close_first = cmd.kind == "g1" and not old.simulated
        if close_first:
            self.close_backend(old)
        try:
            new = rt.backend_factory(cmd)
        except Exception as exc:  # noqa: BLE001  (a bad host or a missing camera keeps a working backend)
            reason = f"cannot switch to {cmd.kind}: {exc}"
            if close_first:
                restored, how = self._reopen_after_failed_switch(old)
                self._install_backend(restored, old.name)
                reason += f"; {how}"
            self.session_event("backend_switch_failed", reason)
            raise RuntimeCommandError(reason) from exc
        if not close_first:
            self.close_backend(old)
        self._install_backend(new, old.name)

    def close_backend(self, backend: RobotBackend) -> None:
        try:
            backend.close()
        except Exception as exc:  # noqa: BLE001
            self.errors.append(f"closing the {backend.name} backend: {exc!r}")

    def _reopen_after_failed_switch(self, old: RobotBackend) -> tuple[RobotBackend, str]:
        """After the old g1 backend was closed for a switch that failed: reopen it, else the simulation."""
        factory = self._rt.backend_factory
        cfg = getattr(old, "config", None)
        try:
            again = C.SwitchBackend(kind="g1", sonic_host=cfg.sonic_host, planner_port=cfg.planner_port,
                                    state_port=cfg.state_port, camera=cfg.camera)  # fmt: skip
            return factory(again), (f"the previous g1 backend (planner port {cfg.planner_port}, "
                                    f"state port {cfg.state_port}) was reopened")  # fmt: skip
        except Exception as exc:  # noqa: BLE001
            log.error("reopening the previous g1 backend failed: %r", exc)
            return factory(C.SwitchBackend(kind="sim")), f"reopening the previous g1 backend failed " \
                                                         f"({exc!r}): running on the simulation"

    def _install_backend(self, new: RobotBackend, old_name: str) -> None:
        rt = self._rt
        rt.prepare_frontend(new)
        rt.backend = new
        rt.scheduler.restart(new.now_s())
        rt.steps.forget_robot()
        rt.tracker.clear_clocks()
        rt.steps.reset_core()
        rt.watchdog.disarm()
        if not new.simulated:
            rt.realtime = True  # a robot runs on its own clock
        self.session_event("backend", f"{old_name} -> {new.name}")
        self.set_state(SessionState.IDLE, f"backend {new.name}")

    # ================================================================ events, safe stop, faults
    def handle_backend_events(self) -> None:
        rt = self._rt
        for ev in rt.backend.poll_events():
            kind = ev.get("event")
            if kind == "launch":
                rt.steps.reset_core()  # a new ball: the last one's track, plans and swing are history
                rt.steps.clear_pending_latency()
                self.session_event("launch", f"trial {ev['index']}")
            elif kind == "fall":  # the sonic executor's fall monitor: ZMP outside the support polygon too long
                self.session_event("fall", f"robot fell at t = {ev['t_s']:.2f} s (ZMP outside the support polygon)")
            elif kind == "outcome":
                rt.builder.note_outcome(ev)
                self.record("/trials", ev["t_s"], P.trial_payload(ev))

    def safe_stop(self, state: SessionState, reason: str) -> None:
        """Never raises: the backend's hold + stop is attempted whatever else fails, then the state changes."""
        rt = self._rt
        self.state = state  # first: the command loop publishes nothing more from here on
        try:
            t = rt.backend.now_s()
        except Exception:  # noqa: BLE001
            t = rt.steps.robot_t_s
        for step, action in (("backend safe stop", rt.backend.safe_stop),
                             ("swing e-stop", lambda: rt.core.swing.step(t, None, rt.steps.base_pose(), estop=True)),
                             ("launch queue", self._clear_launches),
                             ("pipeline note", lambda: rt.backend.note_pipeline(False, False))):  # fmt: skip
            try:
                action()
            except Exception as exc:  # noqa: BLE001  (each step is independent of the others)
                self.errors.append(f"safe stop: {step} failed: {exc!r}")
                log.error("safe stop: %s failed: %r", step, exc)
        rt.watchdog.disarm()
        self.set_state(state, reason)

    def fault(self, reason: str) -> None:
        tracker = self._rt.tracker
        tracker.count("faults")
        stopped = self.state not in (SessionState.RUNNING, SessionState.PAUSED)
        if stopped and reason == self._last_fault_reason:
            tracker.count("faults_repeated")  # already safe-stopped for this: count, do not flood the log
            return
        self._last_fault_reason = reason
        self.error(reason)
        if self.state in (SessionState.RUNNING, SessionState.PAUSED):
            self.safe_stop(SessionState.FAULT, f"fault: {reason}")
        elif self.state != SessionState.ESTOPPED:
            self.set_state(SessionState.FAULT, f"fault: {reason}")

    def error(self, message: str) -> None:
        log.error("%s", message)
        self.errors.append(f"t={self._rt.backend.now_s():.3f}s {message}")
        self._rt.publish_snapshot()

    def set_state(self, state: SessionState, detail: str) -> None:
        self.state = state
        self._rt.steps.plan_worker.invalidate()  # a plan in flight was made for the swing before this change
        self.session_event("state", detail)
        self._rt.publish_snapshot()

    # ================================================================ recording
    def session_event(self, event: str, detail: str = "") -> None:
        self.record("/session", self._rt.backend.now_s(), P.session_payload(event, self.state.value, detail))

    def record(self, topic: str, t: float, payload: dict) -> None:
        recorder = self._rt.recorder
        if recorder is None:
            return
        try:
            recorder.write(topic, t, payload)
        except Exception as exc:  # noqa: BLE001  (a recording problem must not stop the robot)
            recorder.writer_errors += 1
            if recorder.writer_errors == 1:
                log.exception("recording error on %s", topic)
                self.errors.append(f"recording error: {exc!r}")
