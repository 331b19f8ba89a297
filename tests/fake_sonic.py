"""A stand-in for SONIC's deploy in tests: a g1_debug publisher that can be poisoned, and a tap on the planner port.

The tap is a second SUB on the bridge's PUB socket, like the deploy's own: it sees exactly the
bytes that leave the bridge, with their receive times (time.monotonic()).
"""
from __future__ import annotations

import socket
import threading
import time

import zmq

from pipeline.sonic.protocol import COMMAND_TOPIC, PLANNER_TOPIC, decode_command, decode_planner
from pipeline.sonic.state import StatePublisher


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def standing_state() -> dict:
    """A plausible g1_debug map: upright, joints at zero, nothing moving. SONIC's map has no position: the
    backend's estimator puts the robot at its configured start spot (G1BackendConfig.robot_state)."""
    return {"base_quat": [1.0, 0.0, 0.0, 0.0], "base_ang_vel": [0.0, 0.0, 0.0], "body_q": [0.0] * 29,
            "body_dq": [0.0] * 29}  # fmt: skip


class FakeSonicState:
    """Publishes ``state`` (a g1_debug map) at rate_hz on a thread; assign ``state`` to change it."""

    def __init__(self, port: int, rate_hz: float = 100.0) -> None:
        self.pub = StatePublisher(f"tcp://127.0.0.1:{port}")
        self.state: dict | None = standing_state()
        self._period = 1.0 / rate_hz
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if self.state is not None:
                self.pub.publish(self.state)
            self._stop.wait(self._period)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.pub.close()


class PlannerTap:
    """SUB on the bridge's port: (t_recv, "planner", PlannerMessage) and (t_recv, "command", CommandMessage)."""

    def __init__(self, port: int) -> None:
        self._ctx = zmq.Context()
        self._sock = self._ctx.socket(zmq.SUB)
        self._sock.setsockopt(zmq.LINGER, 0)
        self._sock.setsockopt(zmq.RECONNECT_IVL, 20)
        self._sock.setsockopt(zmq.SUBSCRIBE, b"")
        self._sock.connect(f"tcp://127.0.0.1:{port}")
        self.messages: list[tuple[float, str, object]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        poller = zmq.Poller()
        poller.register(self._sock, zmq.POLLIN)
        while not self._stop.is_set():
            if not poller.poll(20):
                continue
            data = self._sock.recv()
            t = time.monotonic()
            if data.startswith(PLANNER_TOPIC):
                item = (t, "planner", decode_planner(data))
            elif data.startswith(COMMAND_TOPIC):
                item = (t, "command", decode_command(data))
            else:
                continue
            with self._lock:
                self.messages.append(item)

    def snapshot(self) -> list[tuple[float, str, object]]:
        with self._lock:
            return list(self.messages)

    def moving_after(self, t_s: float) -> list[tuple[float, object]]:
        """Planner messages in a moving mode (not IDLE) received after t_s."""
        return [(t, m) for t, kind, m in self.snapshot() if kind == "planner" and t > t_s and m.mode != 0]

    def stops_after(self, t_s: float) -> list[float]:
        return [t for t, kind, m in self.snapshot() if kind == "command" and t > t_s and m.stop]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._sock.close(0)
        self._ctx.term()


def wait_for(predicate, timeout_s: float, poll_s: float = 0.005) -> float | None:
    """time.monotonic() when predicate() first held, or None after timeout_s."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if predicate():
            return time.monotonic()
        time.sleep(poll_s)
    return None
