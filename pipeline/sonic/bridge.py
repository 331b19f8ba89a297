"""ZMQ PUB bridge to SONIC's deploy: binds :5556 and streams the latest clamped planner message."""
from __future__ import annotations

import collections
import logging
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from pipeline.sonic.protocol import CommandMessage, PlannerMessage, encode_command, encode_planner
from pipeline.sonic.state import RateLimitedLog
from pipeline.sonic.safety import IDLE_MODE, SafetyLimits, SafetyReport, clamp_planner, safe_hold_message

logger = logging.getLogger(__name__)


class BridgeError(RuntimeError):
    """The bridge cannot send: closed, or its streaming thread died (the cause is chained)."""


@dataclass(frozen=True, kw_only=True)
class BridgeConfig:
    """SONIC bridge settings.

    endpoint: ZMQ endpoint the PUB socket binds (SONIC's deploy connects to it); a port of ``*``
        picks a free one, see ``SonicBridge.endpoint`` [-]
    rate_hz: planner republish rate; SONIC drops to IDLE after 1 s without one, its own VR client
        sends 20 Hz, its policy runs at 50 Hz [Hz]
    linger_ms: how long close() may wait for unsent messages [ms]
    send_hwm: PUB high-water mark; old messages are dropped beyond it, never queued up [messages]
    start_resend_s: after start_planner(), also repeat the start command on every tick for this
        long, so a deploy that connects late (ZMQ slow joiner) still sees it; repeats are harmless
        because the deploy only acts on start when not already started [s]
    rate_window_s: window of the measured send rate [s]
    limits: safety envelope every planner message is clamped to
    """

    endpoint: str = "tcp://*:5556"
    rate_hz: float = 50.0
    linger_ms: int = 100
    send_hwm: int = 10
    start_resend_s: float = 1.0
    rate_window_s: float = 1.0
    limits: SafetyLimits = field(default_factory=SafetyLimits)

    def __post_init__(self) -> None:
        if not 2.0 <= self.rate_hz <= 1000.0:
            raise ValueError(f"rate_hz must be in [2, 1000] Hz (SONIC times out after 1 s), got {self.rate_hz}")
        if self.linger_ms < 0 or self.send_hwm < 1:
            raise ValueError(f"linger_ms must be >= 0 and send_hwm >= 1, got {self.linger_ms}, {self.send_hwm}")


@dataclass(frozen=True, kw_only=True)
class BridgeStats:
    """Counters of one bridge.

    sent: planner messages sent; commands_sent: command messages sent; clamped: targets with a
    clamped field; held: targets replaced by the hold; errors: failed sends / thread deaths;
    send_rate_hz: measured planner rate over the last rate_window_s [Hz]; last_send_t_s:
    time.monotonic() of the last planner send, None before the first [s]; streaming: the thread runs.
    """

    sent: int
    commands_sent: int
    clamped: int
    held: int
    errors: int
    send_rate_hz: float
    last_send_t_s: float | None
    streaming: bool


def _is_hold(msg: PlannerMessage) -> bool:
    """An IDLE message with no movement (what a stopped bridge may still send)."""
    return msg.mode == IDLE_MODE and not bool(np.any(np.asarray(msg.movement, dtype=float)))


class SonicBridge:
    """Publishes SONIC's `command` and `planner` topics on one PUB socket.

    Thread-safe: set_target / publish_now / start_planner / stop may be called from any thread;
    every send goes through one lock because ZMQ sockets are not thread-safe.
    """

    def __init__(self, config: BridgeConfig = BridgeConfig(), *, context: zmq.Context | None = None) -> None:
        self.config = config
        self._own_context = context is None
        import zmq  # imported on use: the config and the core stay importable without pyzmq

        self._context = context or zmq.Context()
        self._socket = self._context.socket(zmq.PUB)
        self._socket.setsockopt(zmq.LINGER, config.linger_ms)
        self._socket.setsockopt(zmq.SNDHWM, config.send_hwm)
        try:
            self._socket.bind(config.endpoint)
        except zmq.ZMQError as exc:
            self._socket.close(0)
            if self._own_context:
                self._context.term()
            raise BridgeError(f"cannot bind SONIC bridge to {config.endpoint!r}: {exc}") from exc
        self.endpoint: str = self._socket.getsockopt_string(zmq.LAST_ENDPOINT)
        self._send_lock = threading.Lock()
        self._state_lock = threading.Lock()
        self._hold = safe_hold_message()
        self._target = self._hold
        self._encoded_target = encode_planner(self._target)
        self._start_until = 0.0
        self._log_held = RateLimitedLog(logger)
        self._stopped = False  # after stop(): only the hold may be streamed until start_planner()
        self._sent = self._commands_sent = self._clamped = self._held = self._errors = 0
        self._send_times: collections.deque[float] = collections.deque()
        self._last_send: float | None = None
        self._error: BaseException | None = None
        self._stop_event = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False
        logger.info("SONIC bridge bound to %s (%.0f Hz)", self.endpoint, config.rate_hz)

    # ------------------------------------------------------------------ commands
    def send_command(self, msg: CommandMessage) -> None:
        """Send one `command` message now."""
        self._send(encode_command(msg))
        with self._state_lock:
            self._commands_sent += 1

    def start_planner(self) -> None:
        """Send start=1, planner=1 and start streaming; the start is repeated for start_resend_s."""
        with self._state_lock:
            self._stopped = False
        self.send_command(CommandMessage(start=True, stop=False, planner=True))
        with self._state_lock:
            self._start_until = time.monotonic() + self.config.start_resend_s
        self.start_streaming()

    def stop(self, facing_world=None) -> None:
        """The stop sequence: the target becomes the hold, the stream ends, then stop=1 is sent.

        It cannot be skipped: the latch, the hold target and the stream's end happen before any
        send, so a failed send still leaves nothing moving on the wire; until start_planner(),
        every target set or published is replaced by the hold. ``facing_world`` (3,) is the
        hold's facing (default: the current target's). Raises BridgeError only after all of it,
        when the stop command itself could not be sent.
        """
        with self._state_lock:
            self._stopped = True
            self._start_until = 0.0
            facing = self._target.facing if facing_world is None else facing_world
            self._hold = safe_hold_message(facing)
            self._target = self._hold
            self._encoded_target = encode_planner(self._hold)
        self.stop_streaming()
        self.send_command(CommandMessage(start=False, stop=True, planner=True))

    @property
    def stopped(self) -> bool:
        """stop() was called and start_planner() not since: only the hold goes out."""
        with self._state_lock:
            return self._stopped

    # ------------------------------------------------------------------ targets
    def _accept(self, msg: PlannerMessage) -> tuple[PlannerMessage, SafetyReport]:
        with self._state_lock:
            hold = safe_hold_message(self._target.facing)
            if self._stopped and not _is_hold(msg):
                safe, report = hold, SafetyReport(held=True, reasons=("bridge stopped: only the hold until start_planner()",))
            else:
                safe, report = clamp_planner(msg, self.config.limits, hold)
            if report.held:
                self._held += 1
                self._log_held("planner target replaced by hold: %s", "; ".join(report.reasons))
            elif report.clamped:
                self._clamped += 1
                logger.debug("planner target clamped: %s", "; ".join(report.reasons))
            self._target = safe
            self._hold = hold
            self._encoded_target = encode_planner(safe)
        return safe, report

    def set_target(self, msg: PlannerMessage) -> SafetyReport:
        """Replace the streamed target (clamped through safety.py). Raises BridgeError if the
        stream thread has died."""
        self._raise_if_failed()
        return self._accept(msg)[1]

    def publish_now(self, msg: PlannerMessage) -> SafetyReport:
        """Clamp, make it the target and send it immediately (lockstep use, e.g. a simulator)."""
        self._raise_if_failed()
        _, report = self._accept(msg)
        self._send_target()
        return report

    @property
    def target(self) -> PlannerMessage:
        """The (clamped) planner message currently streamed."""
        with self._state_lock:
            return self._target

    # ------------------------------------------------------------------ streaming
    def start_streaming(self) -> None:
        """Start the thread that republishes the target at rate_hz (no-op when running)."""
        self._raise_if_failed()
        if self._closed:
            raise BridgeError("bridge is closed")
        if self._thread is not None and self._thread.is_alive():
            return
        self._stop_event.clear()
        self._thread = threading.Thread(target=self._run, name="sonic-bridge", daemon=True)
        self._thread.start()

    def stop_streaming(self, timeout_s: float = 2.0) -> None:
        """Stop the stream thread and wait for it."""
        self._stop_event.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout_s)
            if thread.is_alive():
                logger.error("SONIC bridge stream thread did not stop within %.1f s", timeout_s)
        self._thread = None

    def _run(self) -> None:
        period = 1.0 / self.config.rate_hz
        next_t = time.monotonic()
        try:
            while not self._stop_event.is_set():
                now = time.monotonic()
                with self._state_lock:
                    resend_start = now < self._start_until
                if resend_start:
                    self.send_command(CommandMessage(start=True, stop=False, planner=True))
                self._send_target()
                next_t += period
                delay = next_t - time.monotonic()
                if delay < -period:  # fell behind (loaded machine): do not burst to catch up
                    next_t = time.monotonic()
                    delay = 0.0
                if delay > 0.0 and self._stop_event.wait(delay):
                    break
        except BaseException as exc:  # surfaced through .error and the next set_target
            with self._state_lock:
                self._error = exc
                self._errors += 1
            logger.exception("SONIC bridge stream stopped by an error")

    def _send_target(self) -> None:
        with self._state_lock:
            payload = self._encoded_target
        self._send(payload)
        now = time.monotonic()
        with self._state_lock:
            self._sent += 1
            self._last_send = now
            self._send_times.append(now)
            horizon = now - self.config.rate_window_s
            while self._send_times and self._send_times[0] < horizon:
                self._send_times.popleft()

    def _send(self, payload: bytes) -> None:
        import zmq  # imported on use: the config and the core stay importable without pyzmq

        with self._send_lock:
            if self._closed:
                raise BridgeError("bridge is closed")
            try:
                self._socket.send(payload, copy=False)
            except zmq.ZMQError as exc:
                with self._state_lock:
                    self._errors += 1
                raise BridgeError(f"send on {self.endpoint} failed: {exc}") from exc

    # ------------------------------------------------------------------ status
    @property
    def error(self) -> BaseException | None:
        """The exception that stopped the stream thread, or None."""
        with self._state_lock:
            return self._error

    def _raise_if_failed(self) -> None:
        err = self.error
        if err is not None:
            raise BridgeError(f"SONIC bridge stream died: {err!r}") from err

    @property
    def streaming(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def stats(self) -> BridgeStats:
        """Snapshot of the counters and the measured send rate."""
        with self._state_lock:
            times = list(self._send_times)
            rate = (len(times) - 1) / (times[-1] - times[0]) if len(times) >= 2 and times[-1] > times[0] else 0.0
            return BridgeStats(
                sent=self._sent,
                commands_sent=self._commands_sent,
                clamped=self._clamped,
                held=self._held,
                errors=self._errors,
                send_rate_hz=rate,
                last_send_t_s=self._last_send,
                streaming=self.streaming,
            )

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        """Stop the thread and close the socket (bounded by linger_ms); idempotent."""
        if self._closed:
            return
        self.stop_streaming()
        with self._send_lock:
            self._closed = True
            self._socket.close(self.config.linger_ms)
        if self._own_context:
            self._context.term()
        logger.info("SONIC bridge on %s closed", self.endpoint)

    def __enter__(self) -> SonicBridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
