"""SONIC's `g1_debug` robot-state stream (port 5557): msgpack codec, subscriber and publisher.

Framing matches the deploy's ``ZMQOutputHandler``: one single-part ZMQ message per control tick,
``[topic bytes][msgpack map]``, the topic (``g1_debug``) prepended directly so subscribers can
filter by prefix. Arrays are msgpack arrays of doubles (not numpy bytes); joints are in MuJoCo
order. The same socket also carries ``robot_config`` (every ~2 s), which we filter out.
"""
from __future__ import annotations

import logging
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from pipeline.sonic.protocol import ProtocolError

logger = logging.getLogger(__name__)

G1_DEBUG_TOPIC = b"g1_debug"
NUM_BODY_JOINTS = 29


# The widest G1 joint range (shoulder pitch, -3.0892 .. 2.6704 rad in Unitree's g1_29dof MJCF): a
# default bound on every joint when the model's own limits are not given.
G1_WIDEST_JOINT_LIMIT_RAD = 3.0892


class StateDecodeError(ProtocolError):
    """A g1_debug message that is not a msgpack map with the expected keys, sizes and plausible values."""


@dataclass(frozen=True, kw_only=True)
class StateLimits:
    """Plausibility bounds a decoded g1_debug state must meet, or it is dropped as malformed.

    q_lower_rad, q_upper_rad: per-joint position limits (29,) in MuJoCo order, or None for
        +/- G1_WIDEST_JOINT_LIMIT_RAD on every joint [rad]
    q_margin_rad: tolerance beyond the limits (encoder noise, a joint pushed slightly past its
        soft stop), >= 0 [rad]
    max_abs_dq_radps: bound on joint velocities; the G1's fastest joints peak near 30 rad/s
        (Unitree G1 motor specs), so 100 is a fault, not a motion [rad/s]
    max_abs_ang_vel_radps: bound on the pelvis angular velocity [rad/s]
    quat_norm_tolerance: |norm(base_quat) - 1| above this is a malformed IMU quaternion (SONIC
        sends the IMU's unit quaternion in float32 precision), in (0, 1) [-]
    """

    q_lower_rad: tuple[float, ...] | None = None
    q_upper_rad: tuple[float, ...] | None = None
    q_margin_rad: float = 0.2
    max_abs_dq_radps: float = 100.0
    max_abs_ang_vel_radps: float = 50.0
    quat_norm_tolerance: float = 0.05

    def __post_init__(self) -> None:
        for name in ("q_lower_rad", "q_upper_rad"):
            v = getattr(self, name)
            if v is not None and (len(v) != NUM_BODY_JOINTS or not all(np.isfinite(v))):
                raise ValueError(f"StateLimits.{name} needs {NUM_BODY_JOINTS} finite values, got {v!r}")
        if not self.q_margin_rad >= 0.0:
            raise ValueError(f"StateLimits.q_margin_rad must be >= 0, got {self.q_margin_rad}")
        if not (self.max_abs_dq_radps > 0.0 and self.max_abs_ang_vel_radps > 0.0):
            raise ValueError("StateLimits velocity bounds must be > 0")
        if not 0.0 < self.quat_norm_tolerance < 1.0:
            raise ValueError(f"StateLimits.quat_norm_tolerance must be in (0, 1), got {self.quat_norm_tolerance}")

    @classmethod
    def for_kinematics(cls, kinematics, **kwargs) -> StateLimits:
        """Per-joint limits from a model with ``q_lower`` / ``q_upper`` (29,) (pipeline.kinematics.g1)."""
        return cls(q_lower_rad=tuple(map(float, kinematics.q_lower)), q_upper_rad=tuple(map(float, kinematics.q_upper)),
                   **kwargs)  # fmt: skip

    def q_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) (29,) including the margin [rad]."""
        lo = np.full(NUM_BODY_JOINTS, -G1_WIDEST_JOINT_LIMIT_RAD) if self.q_lower_rad is None else np.array(self.q_lower_rad)
        hi = np.full(NUM_BODY_JOINTS, G1_WIDEST_JOINT_LIMIT_RAD) if self.q_upper_rad is None else np.array(self.q_upper_rad)
        return lo - self.q_margin_rad, hi + self.q_margin_rad


DEFAULT_STATE_LIMITS = StateLimits()


def _to_msgpack_native(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): _to_msgpack_native(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_to_msgpack_native(v) for v in value]
    return value


def encode_g1_debug(state: Mapping[str, Any], topic: bytes = G1_DEBUG_TOPIC) -> bytes:
    """``topic + msgpack(map)``; numpy arrays become lists of doubles, as the deploy sends."""
    try:
        payload = msgpack.packb(_to_msgpack_native(state), use_bin_type=True)
    except (TypeError, ValueError) as exc:
        raise StateDecodeError(f"state is not msgpack-serialisable: {exc}") from None
    return topic + payload


def decode_g1_debug(data: bytes, topic: bytes = G1_DEBUG_TOPIC) -> dict[str, Any]:
    """Parse one g1_debug message into its raw map (lists stay lists)."""
    if not data.startswith(topic):
        raise StateDecodeError(f"message does not start with topic {topic!r} (got {bytes(data[:16])!r})")
    try:
        payload = msgpack.unpackb(data[len(topic) :], raw=False, strict_map_key=False)
    except (msgpack.UnpackException, ValueError, TypeError) as exc:
        raise StateDecodeError(f"g1_debug payload is not valid msgpack: {exc}") from None
    if not isinstance(payload, dict):
        raise StateDecodeError(f"g1_debug payload must be a map, got {type(payload).__name__}")
    return payload


@dataclass(frozen=True, kw_only=True, eq=False)
class RobotState:
    """The robot state SONIC reports each tick.

    t_s: receive time, time.monotonic() [s]
    base_quat_wxyz: pelvis IMU orientation (4,) [-]
    base_ang_vel: pelvis angular velocity (3,) [rad/s]
    body_q: joint positions (29,), MuJoCo order [rad]
    body_dq: joint velocities (29,), MuJoCo order [rad/s]
    raw: the whole decoded map (all other keys: last_action, vr_3point_*, ...)
    """

    t_s: float
    base_quat_wxyz: np.ndarray
    base_ang_vel: np.ndarray
    body_q: np.ndarray
    body_dq: np.ndarray
    raw: dict[str, Any]


def _vector(raw: Mapping[str, Any], key: str, size: int) -> np.ndarray:
    if key not in raw:
        raise StateDecodeError(f"g1_debug map has no {key!r} (keys: {sorted(raw)[:12]}...)")
    try:
        arr = np.asarray(raw[key], dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise StateDecodeError(f"g1_debug {key!r} is not numeric: {exc}") from None
    if arr.size != size:
        raise StateDecodeError(f"g1_debug {key!r} must have {size} values, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        bad = [int(i) for i in np.flatnonzero(~np.isfinite(arr))[:6]]
        raise StateDecodeError(f"g1_debug {key!r} has non-finite values at {bad}")
    arr.flags.writeable = False
    return arr


def _check_bound(arr: np.ndarray, key: str, bound: float, unit: str) -> None:
    worst = int(np.argmax(np.abs(arr)))
    if abs(arr[worst]) > bound:
        raise StateDecodeError(f"g1_debug {key!r}[{worst}] = {arr[worst]:.4g} {unit} is beyond +/-{bound:g} {unit}")


def robot_state_from_map(raw: Mapping[str, Any], t_s: float, limits: StateLimits = DEFAULT_STATE_LIMITS) -> RobotState:
    """Validate a decoded g1_debug map and wrap it.

    Raises StateDecodeError for a missing or mis-sized field, a non-finite value, a joint beyond
    its limit plus ``limits.q_margin_rad``, an implausible velocity or a non-unit base quaternion:
    such a state would poison forward kinematics and every command computed from it.
    """
    t_s = float(t_s)
    if not np.isfinite(t_s):
        raise StateDecodeError(f"receive time must be finite, got {t_s}")
    quat = _vector(raw, "base_quat", 4)
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > limits.quat_norm_tolerance:
        raise StateDecodeError(f"g1_debug 'base_quat' has norm {norm:.4g}, not a unit quaternion "
                               f"(tolerance {limits.quat_norm_tolerance})")  # fmt: skip
    ang_vel = _vector(raw, "base_ang_vel", 3)
    _check_bound(ang_vel, "base_ang_vel", limits.max_abs_ang_vel_radps, "rad/s")
    q = _vector(raw, "body_q", NUM_BODY_JOINTS)
    lo, hi = limits.q_bounds()
    outside = np.flatnonzero((q < lo) | (q > hi))
    if outside.size:
        i = int(outside[0])
        raise StateDecodeError(f"g1_debug 'body_q'[{i}] = {q[i]:.4g} rad is outside its limits "
                               f"[{lo[i]:.3f}, {hi[i]:.3f}] rad (margin included); {outside.size} joint(s) outside")  # fmt: skip
    dq = _vector(raw, "body_dq", NUM_BODY_JOINTS)
    _check_bound(dq, "body_dq", limits.max_abs_dq_radps, "rad/s")
    return RobotState(t_s=t_s, base_quat_wxyz=quat, base_ang_vel=ang_vel, body_q=q, body_dq=dq, raw=dict(raw))


class RateLimitedLog:
    """Logs the first of a kind of event at once, then at most one summary per ``interval_s`` [s].

    A malformed stream (30-500 messages/s) must be counted and visible, not flood the log.
    """

    def __init__(self, log: logging.Logger, interval_s: float = 5.0, level: int = logging.WARNING) -> None:
        self._log, self._interval_s, self._level = log, interval_s, level
        self._last_t = -float("inf")
        self._suppressed = 0

    def __call__(self, msg: str, *args: object) -> bool:
        """Log now or count the event as suppressed; True when it was logged."""
        now = time.monotonic()
        if now - self._last_t < self._interval_s:
            self._suppressed += 1
            return False
        more = f" ({self._suppressed} more since the last report)" if self._suppressed else ""
        self._log.log(self._level, msg + more, *args)
        self._last_t, self._suppressed = now, 0
        return True


class StateSubscriber:
    """Background SUB on SONIC's g1_debug stream; ``latest()`` returns the newest state."""

    def __init__(
        self,
        endpoint: str = "tcp://localhost:5557",
        *,
        topic: bytes = G1_DEBUG_TOPIC,
        poll_timeout_ms: int = 50,
        context: zmq.Context | None = None,
        limits: StateLimits = DEFAULT_STATE_LIMITS,
    ) -> None:
        self.endpoint = endpoint
        self.topic = topic
        self.limits = limits
        self._log_drop = RateLimitedLog(logger)
        self._own_context = context is None
        import zmq  # imported on use: the config and the core stay importable without pyzmq

        self._context = context or zmq.Context()
        self._socket = self._context.socket(zmq.SUB)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.setsockopt(zmq.RCVHWM, 10)
        self._socket.setsockopt(zmq.RECONNECT_IVL, 50)
        self._socket.setsockopt(zmq.SUBSCRIBE, topic)
        self._socket.connect(endpoint)
        self._poll_timeout_ms = poll_timeout_ms
        self._lock = threading.Lock()
        self._new_state = threading.Condition(self._lock)
        self._latest: RobotState | None = None
        self.received = 0
        self.decode_errors = 0
        self._error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sonic-state", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import zmq  # imported on use: the config and the core stay importable without pyzmq

        poller = zmq.Poller()
        poller.register(self._socket, zmq.POLLIN)
        try:
            while not self._stop.is_set():
                if not poller.poll(self._poll_timeout_ms):
                    continue
                data = self._socket.recv()
                t_s = time.monotonic()
                # SUB filtering is by prefix: a longer topic sharing it fails to decode and is counted.
                try:
                    state = robot_state_from_map(decode_g1_debug(data, self.topic), t_s, self.limits)
                except StateDecodeError as exc:
                    with self._lock:
                        self.decode_errors += 1
                        count = self.decode_errors
                    self._log_drop("dropped a malformed g1_debug message (%d so far): %s", count, exc)
                    continue
                with self._new_state:
                    self._latest = state
                    self.received += 1
                    self._new_state.notify_all()
        except BaseException as exc:
            with self._lock:
                self._error = exc
            logger.exception("g1_debug subscriber stopped by an error")

    def latest(self) -> RobotState | None:
        """Newest state, or None before the first one."""
        with self._lock:
            return self._latest

    def wait_for_state(self, timeout_s: float, *, newer_than: int = 0) -> RobotState | None:
        """Block until more than ``newer_than`` states were received, or the timeout [s]."""
        with self._new_state:
            self._new_state.wait_for(lambda: self.received > newer_than, timeout=timeout_s)
            return self._latest if self.received > newer_than else None

    def staleness_s(self) -> float:
        """Seconds since the last state arrived (inf before the first) [s]."""
        with self._lock:
            return float("inf") if self._latest is None else time.monotonic() - self._latest.t_s

    @property
    def error(self) -> BaseException | None:
        with self._lock:
            return self._error

    def close(self) -> None:
        """Stop the thread and close the socket; idempotent."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(2.0)
        self._socket.close(0)
        if self._own_context:
            self._context.term()

    def __enter__(self) -> StateSubscriber:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class StatePublisher:
    """PUB side of g1_debug, so our simulator can stand in for SONIC's deploy."""

    def __init__(
        self,
        endpoint: str = "tcp://*:5557",
        *,
        topic: bytes = G1_DEBUG_TOPIC,
        context: zmq.Context | None = None,
    ) -> None:
        self.topic = topic
        self._own_context = context is None
        import zmq  # imported on use: the config and the core stay importable without pyzmq

        self._context = context or zmq.Context()
        self._socket = self._context.socket(zmq.PUB)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.setsockopt(zmq.SNDHWM, 10)  # the deploy's setting: drop, never queue
        self._socket.bind(endpoint)
        self.endpoint: str = self._socket.getsockopt_string(zmq.LAST_ENDPOINT)
        self._lock = threading.Lock()
        self._closed = False
        self.published = 0

    def publish(self, state: Mapping[str, Any]) -> None:
        """Send one state map (thread-safe)."""
        data = encode_g1_debug(state, self.topic)
        with self._lock:
            if self._closed:
                raise RuntimeError("StatePublisher is closed")
            self._socket.send(data, copy=False)
            self.published += 1

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._socket.close(0)
        if self._own_context:
            self._context.term()

    def __enter__(self) -> StatePublisher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
