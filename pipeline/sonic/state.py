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
import zmq

from pipeline.sonic.protocol import ProtocolError

logger = logging.getLogger(__name__)

G1_DEBUG_TOPIC = b"g1_debug"
NUM_BODY_JOINTS = 29


class StateDecodeError(ProtocolError):
    """A g1_debug message that is not a msgpack map with the expected keys and sizes."""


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
    arr.flags.writeable = False
    return arr


def robot_state_from_map(raw: Mapping[str, Any], t_s: float) -> RobotState:
    """Validate a decoded g1_debug map and wrap it."""
    return RobotState(
        t_s=float(t_s),
        base_quat_wxyz=_vector(raw, "base_quat", 4),
        base_ang_vel=_vector(raw, "base_ang_vel", 3),
        body_q=_vector(raw, "body_q", NUM_BODY_JOINTS),
        body_dq=_vector(raw, "body_dq", NUM_BODY_JOINTS),
        raw=dict(raw),
    )


class StateSubscriber:
    """Background SUB on SONIC's g1_debug stream; ``latest()`` returns the newest state."""

    def __init__(
        self,
        endpoint: str = "tcp://localhost:5557",
        *,
        topic: bytes = G1_DEBUG_TOPIC,
        poll_timeout_ms: int = 50,
        context: zmq.Context | None = None,
    ) -> None:
        self.endpoint = endpoint
        self.topic = topic
        self._own_context = context is None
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
                    state = robot_state_from_map(decode_g1_debug(data, self.topic), t_s)
                except StateDecodeError as exc:
                    with self._lock:
                        self.decode_errors += 1
                    logger.debug("dropped g1_debug message: %s", exc)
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
