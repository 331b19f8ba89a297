"""Live loopback ZMQ tests of the SONIC bridge, the g1_debug state stream and the `sonic` CLI."""
from __future__ import annotations

import json
import socket
import threading
import time

import msgpack
import numpy as np
import pytest
import zmq

from cyboracket_console.cli import main
from pipeline.sonic.bridge import BridgeConfig, BridgeError, SonicBridge
from pipeline.sonic.protocol import CommandMessage, PlannerMessage, decode_command, decode_planner
from pipeline.sonic.safety import safe_hold_message
from pipeline.sonic.state import (
    StateDecodeError,
    StatePublisher,
    StateSubscriber,
    decode_g1_debug,
    encode_g1_debug,
    robot_state_from_map,
)

LOOPBACK_ANY_PORT = "tcp://127.0.0.1:*"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Collector:
    """A SUB socket (like SONIC's deploy) draining messages on a thread, bounded waits only."""

    def __init__(self, endpoint: str, topics=(b"",)):
        self._ctx = zmq.Context()
        self._sock = self._ctx.socket(zmq.SUB)
        self._sock.setsockopt(zmq.LINGER, 0)
        self._sock.setsockopt(zmq.RECONNECT_IVL, 20)
        for t in topics:
            self._sock.setsockopt(zmq.SUBSCRIBE, t)
        self._sock.connect(endpoint)
        self.messages: list[tuple[float, bytes]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        poller = zmq.Poller()
        poller.register(self._sock, zmq.POLLIN)
        while not self._stop.is_set():
            if poller.poll(20):
                data = self._sock.recv()
                with self._lock:
                    self.messages.append((time.monotonic(), data))

    def snapshot(self, prefix: bytes = b"") -> list[tuple[float, bytes]]:
        with self._lock:
            return [(t, m) for t, m in self.messages if m.startswith(prefix)]

    def wait_for(self, prefix: bytes, n: int = 1, timeout_s: float = 3.0) -> list[tuple[float, bytes]]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            got = self.snapshot(prefix)
            if len(got) >= n:
                return got
            time.sleep(0.01)
        raise AssertionError(f"received {len(self.snapshot(prefix))} of {n} {prefix!r} messages in {timeout_s} s")

    def close(self):
        self._stop.set()
        self._thread.join(2.0)
        self._sock.close(0)
        self._ctx.term()


@pytest.fixture
def bridge():
    b = SonicBridge(BridgeConfig(endpoint=LOOPBACK_ANY_PORT, rate_hz=50.0, linger_ms=0))
    yield b
    b.close()


@pytest.fixture
def collector(bridge):
    c = Collector(bridge.endpoint)
    yield c
    c.close()


def _planner_after(collector: Collector, t_s: float, timeout_s: float = 3.0) -> bytes:
    """The first planner message received after monotonic time t_s (bounded wait)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        fresh = [m for t, m in collector.snapshot(b"planner") if t > t_s]
        if fresh:
            return fresh[0]
        time.sleep(0.01)
    raise AssertionError(f"no planner message within {timeout_s} s")


def _walk(**kw) -> PlannerMessage:
    base = dict(mode=2, movement=[1, 0, 0], facing=[1, 0, 0], speed=1.0, height=0.75)
    base.update(kw)
    return PlannerMessage(**base)


def test_endpoint_resolves_to_the_bound_port(bridge):
    assert bridge.endpoint.startswith("tcp://127.0.0.1:") and not bridge.endpoint.endswith("*")


def test_start_planner_sends_start_and_streams_at_least_50_hz(bridge, collector):
    bridge.start_planner()
    commands = collector.wait_for(b"command")
    assert decode_command(commands[0][1]).start and decode_command(commands[0][1]).planner
    collector.wait_for(b"planner")
    # Count what the bridge sent over a full second: its thread keeps an absolute schedule, so a
    # late wake-up is made up on the next tick (receipt times in this process's SUB thread are
    # not a clock for it: they include the test runner's own thread scheduling).
    sent0, t0 = bridge.stats().sent, time.monotonic()
    received0 = len(collector.snapshot(b"planner"))
    time.sleep(1.0)
    stats = bridge.stats()
    rate_hz = (stats.sent - sent0) / (time.monotonic() - t0)
    assert 45.0 <= rate_hz <= 55.0, rate_hz  # 50 Hz nominal
    assert stats.streaming and stats.errors == 0
    assert len(collector.snapshot(b"planner")) - received0 >= 0.9 * (stats.sent - sent0)  # and they arrived
    # Before any target, the stream carries the safe hold (IDLE).
    assert decode_planner(collector.snapshot(b"planner")[-1][1]).mode == 0


def test_no_gap_longer_than_a_few_periods(bridge, collector):
    bridge.start_streaming()
    collector.wait_for(b"planner")
    time.sleep(0.5)
    times = np.array([t for t, _ in collector.snapshot(b"planner")])
    assert np.max(np.diff(times)) < 0.25  # SONIC's timeout is 1 s


def test_set_target_streams_the_clamped_message(bridge, collector):
    bridge.start_streaming()
    report = bridge.set_target(_walk(speed=9.0, height=1.3))
    assert set(report.clamped_fields) == {"speed", "height"}
    got = decode_planner(_planner_after(collector, time.monotonic() + 0.05))
    assert got.mode == 2 and got.speed == pytest.approx(2.5) and got.height == pytest.approx(0.85)
    assert bridge.stats().clamped == 1


def test_nan_target_is_replaced_by_hold_keeping_facing(bridge, collector):
    bridge.start_streaming()
    bridge.set_target(_walk(facing=[0, 1, 0], movement=[0, 1, 0]))
    report = bridge.set_target(_walk(speed=float("nan")))
    assert report.held
    assert bridge.target == safe_hold_message((0.0, 1.0, 0.0))
    got = decode_planner(_planner_after(collector, time.monotonic() + 0.05))
    assert got.mode == 0 and got.speed == -1.0
    np.testing.assert_allclose(got.facing, [0, 1, 0])
    np.testing.assert_array_equal(got.movement, [0, 0, 0])
    assert bridge.stats().held == 1


def test_publish_now_sends_that_message_immediately(bridge, collector):
    msg = _walk(vr_position=np.array([0.1, 0.2, -0.2, 0.3, -0.2, -0.1, 0.0, 0.0, 0.4]),
                vr_orientation=[1, 0, 0, 0] * 3, vr_compliance=[0.5, 0.5, 0.0])
    deadline = time.monotonic() + 3.0
    while not collector.snapshot(b"planner") and time.monotonic() < deadline:  # slow joiner
        bridge.publish_now(msg)
        time.sleep(0.02)
    assert decode_planner(collector.snapshot(b"planner")[-1][1]) == msg
    assert not bridge.streaming


def test_stop_sends_stop_and_ends_the_stream(bridge, collector):
    bridge.start_planner()
    collector.wait_for(b"planner")
    bridge.stop()
    assert not bridge.streaming
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        commands = [decode_command(m) for _, m in collector.snapshot(b"command")]
        if commands[-1].stop:
            break
        time.sleep(0.01)
    assert commands[-1] == CommandMessage(start=False, stop=True, planner=True)
    assert not any(c.stop for c in commands[:-1])  # the start pulses came before
    # After stop no more planner messages flow.
    n_planner = len(collector.snapshot(b"planner"))
    time.sleep(0.1)
    assert len(collector.snapshot(b"planner")) == n_planner


def test_after_stop_only_the_hold_leaves_the_bridge_until_start_planner(bridge, collector):
    bridge.start_planner()
    bridge.set_target(_walk(facing=[0, 1, 0]))
    collector.wait_for(b"planner")
    bridge.stop()
    assert bridge.stopped and bridge.target.mode == 0  # the streamed target became the hold at once
    t_stop = time.monotonic()
    report = bridge.publish_now(_walk(mode=3, speed=3.0))  # a late caller still computing motion
    assert report.held and any("stopped" in r for r in report.reasons)
    got = decode_planner(_planner_after(collector, t_stop))
    assert got.mode == 0 and not np.any(got.movement)
    np.testing.assert_allclose(got.facing, [0, 1, 0])  # the last commanded facing, kept
    bridge.start_planner()
    assert not bridge.stopped
    bridge.publish_now(_walk())
    assert bridge.target.mode == 2


def test_close_is_prompt_idempotent_and_final():
    b = SonicBridge(BridgeConfig(endpoint=LOOPBACK_ANY_PORT, linger_ms=100))
    b.start_streaming()
    time.sleep(0.05)
    t0 = time.monotonic()
    b.close()
    b.close()
    assert time.monotonic() - t0 < 1.5
    with pytest.raises(BridgeError, match="closed"):
        b.publish_now(_walk())


def test_stream_thread_failure_is_surfaced(bridge):
    bridge.start_streaming()
    with bridge._state_lock:  # inject a payload the socket cannot send
        bridge._encoded_target = object()
    deadline = time.monotonic() + 2.0
    while bridge.streaming and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not bridge.streaming
    assert isinstance(bridge.error, TypeError)
    assert bridge.stats().errors >= 1
    with pytest.raises(BridgeError, match="stream died"):
        bridge.set_target(_walk())


def test_bind_conflict_is_a_clear_error(bridge):
    with pytest.raises(BridgeError, match="cannot bind"):
        SonicBridge(BridgeConfig(endpoint=bridge.endpoint))


def test_config_rejects_rates_sonic_would_time_out_on():
    with pytest.raises(ValueError, match="rate_hz"):
        BridgeConfig(rate_hz=0.5)


# ----------------------------------------------------------------------------- g1_debug state


def _state_map(seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    return {
        "control_loop_type": "cpp",
        "index": seed,
        "base_quat": (q / np.linalg.norm(q)).tolist(),
        "base_ang_vel": rng.normal(size=3).tolist(),
        "body_torso_quat": [1.0, 0.0, 0.0, 0.0],
        "body_q": rng.uniform(-1.0, 1.0, size=29).tolist(),  # within every G1 joint range
        "body_dq": rng.normal(size=29).tolist(),
        "last_action": rng.normal(size=29).tolist(),
        "delta_heading": 0.1,
    }


def test_g1_debug_framing_is_topic_prefix_plus_msgpack_map():
    state = _state_map(1)
    expected = b"g1_debug" + msgpack.packb(state, use_bin_type=True)
    assert encode_g1_debug(state) == expected
    # numpy inputs go on the wire as plain lists of doubles, as the deploy sends them
    as_numpy = {k: (np.asarray(v) if isinstance(v, list) else v) for k, v in state.items()}
    assert encode_g1_debug(as_numpy) == expected
    assert decode_g1_debug(expected) == state


def test_g1_debug_decode_errors():
    with pytest.raises(StateDecodeError, match="topic"):
        decode_g1_debug(b"robot_config" + msgpack.packb({}))
    with pytest.raises(StateDecodeError, match="msgpack"):
        decode_g1_debug(b"g1_debug\xc1\xc1")
    with pytest.raises(StateDecodeError, match="map"):
        decode_g1_debug(b"g1_debug" + msgpack.packb([1, 2]))
    bad = _state_map()
    bad["body_q"] = bad["body_q"][:28]
    with pytest.raises(StateDecodeError, match="body_q"):
        robot_state_from_map(bad, 0.0)


def _poisoned(key, value, index=0):
    raw = _state_map(1)
    if isinstance(value, list):
        raw[key] = value
    else:
        raw[key] = list(raw[key])
        raw[key][index] = value
    return raw


@pytest.mark.parametrize(
    "key, value, match",
    [
        ("body_q", float("nan"), "non-finite"),
        ("body_q", 1e300, "outside its limits"),
        ("body_q", 3.6, "outside its limits"),  # beyond every G1 joint's range plus the 0.2 rad margin
        ("body_dq", float("inf"), "non-finite"),
        ("body_dq", 500.0, "beyond"),
        ("base_ang_vel", float("-inf"), "non-finite"),
        ("base_quat", [0.0, 0.0, 0.0, 0.0], "unit quaternion"),
        ("base_quat", [float("nan"), 0.0, 0.0, 1.0], "non-finite"),
        ("base_quat", [2.0, 0.0, 0.0, 0.0], "unit quaternion"),
        ("body_q", "fast", "numeric"),
    ],
)
def test_implausible_states_are_rejected(key, value, match):
    """A state that would poison forward kinematics is malformed, like a missing key."""
    with pytest.raises(StateDecodeError, match=match):
        robot_state_from_map(_poisoned(key, value), 0.0)


def test_per_joint_limits_come_from_the_model():
    from pipeline.sonic.state import StateLimits

    lower, upper = tuple([-0.1] * 29), tuple([0.1] * 29)  # a knee-like joint range everywhere
    limits = StateLimits(q_lower_rad=lower, q_upper_rad=upper, q_margin_rad=0.05)
    ok = _poisoned("body_q", [0.14] * 29)
    assert robot_state_from_map(ok, 0.0, limits).body_q[0] == pytest.approx(0.14)
    with pytest.raises(StateDecodeError, match=r"'body_q'\[3\] = 0.16"):
        robot_state_from_map(_poisoned("body_q", [0.0, 0.0, 0.0, 0.16] + [0.0] * 25), 0.0, limits)


def test_a_stream_of_malformed_states_is_counted_and_logged_rate_limited(caplog):
    import logging

    nan_state = _poisoned("body_q", float("nan"))
    with StatePublisher(LOOPBACK_ANY_PORT) as pub, StateSubscriber(pub.endpoint) as sub:
        deadline = time.monotonic() + 3.0
        while sub.received == 0 and time.monotonic() < deadline:  # slow joiner
            pub.publish(_state_map(2))
            time.sleep(0.02)
        assert sub.received > 0
        good = sub.latest()
        with caplog.at_level(logging.WARNING, logger="pipeline.sonic.state"):
            for _ in range(200):
                pub.publish(nan_state)
                time.sleep(0.002)
            deadline = time.monotonic() + 3.0
            while sub.decode_errors < 150 and time.monotonic() < deadline:
                time.sleep(0.02)
        assert sub.decode_errors >= 150
        assert sub.latest() is good  # nothing non-finite replaced the last good state
        assert sub.error is None
        drops = [r for r in caplog.records if "malformed g1_debug" in r.getMessage()]
        assert 1 <= len(drops) <= 2 and not any(r.exc_info for r in drops)


def test_state_pub_sub_round_trip():
    with StatePublisher(LOOPBACK_ANY_PORT) as pub, StateSubscriber(pub.endpoint) as sub:
        assert sub.latest() is None and sub.staleness_s() == float("inf")
        bad = _state_map()
        del bad["body_dq"]
        state = _state_map(3)
        deadline = time.monotonic() + 3.0
        while sub.received == 0 and time.monotonic() < deadline:  # slow joiner
            pub.publish(bad)
            pub.publish(state)
            time.sleep(0.02)
        got = sub.wait_for_state(1.0)
        assert got is not None
        np.testing.assert_array_equal(got.body_q, state["body_q"])
        np.testing.assert_array_equal(got.body_dq, state["body_dq"])
        np.testing.assert_array_equal(got.base_quat_wxyz, state["base_quat"])
        assert got.raw["last_action"] == state["last_action"]
        assert sub.staleness_s() < 1.0
        assert sub.decode_errors >= 1  # the map without body_dq was counted and dropped
        assert sub.error is None


# ----------------------------------------------------------------------------- CLI


def test_cli_send_round_trip(tmp_path, capsys):
    port = _free_port()
    vr = {"vr_position": [0.1, 0.2, -0.2, 0.3, -0.2, -0.1, 0.0, 0.0, 0.4],
          "vr_orientation": [1, 0, 0, 0] * 3, "vr_compliance": [0.5, 0.4, 0.0]}
    vr_file = tmp_path / "targets.json"
    vr_file.write_text(json.dumps(vr))
    collector = Collector(f"tcp://127.0.0.1:{port}")
    try:
        rc = main(["sonic", "send", "--endpoint", f"tcp://127.0.0.1:{port}", "--mode", "WALK",
                   "--movement", "0", "1", "0", "--facing", "1", "0", "0", "--speed", "1.2", "--height", "0.75",
                   "--vr-file", str(vr_file), "--rate", "100", "--count", "20", "--wait", "0.3"])
        assert rc == 0
        collector.wait_for(b"planner", 15)
        commands = [decode_command(m) for _, m in collector.snapshot(b"command")]
        planners = [decode_planner(m) for _, m in collector.snapshot(b"planner")]
    finally:
        collector.close()
    assert commands and commands[0].start and commands[0].planner
    expected = PlannerMessage(2, [0, 1, 0], [1, 0, 0], 1.2, 0.75, **vr)
    assert all(p == expected for p in planners)
    out = capsys.readouterr().out
    assert "sent 20 planner messages" in out and "clamped 0, held 0" in out


def test_cli_send_reports_clamping(capsys):
    rc = main(["sonic", "send", "--endpoint", LOOPBACK_ANY_PORT, "--mode", "RUN", "--movement", "1", "0", "0",
               "--speed", "9", "--count", "3", "--rate", "100", "--wait", "0", "--no-start"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "clamped 3" in out and "speed 9.000 clamped" in out and "start command skipped" in out


@pytest.mark.parametrize(
    "argv",
    [
        ["--speed", "nan"],
        ["--mode", "FLY"],
        ["--mode", "99"],
        ["--count", "0"],
        ["--rate", "0.1"],
        ["--vr-file", "/nonexistent/targets.json"],
        ["--endpoint", "not-an-endpoint"],
    ],
)
def test_cli_send_bad_input_exits_2(argv, capsys):
    assert main(["sonic", "send", "--wait", "0", *argv]) == 2
    assert "error:" in capsys.readouterr().err


def test_cli_send_bad_vr_file_exits_2(tmp_path, capsys):
    f = tmp_path / "vr.json"
    f.write_text(json.dumps({"vr_position": [0.0] * 8}))
    assert main(["sonic", "send", "--endpoint", LOOPBACK_ANY_PORT, "--wait", "0", "--vr-file", str(f)]) == 2
    assert "vr_position must be a list of 9" in capsys.readouterr().err


def test_cli_send_wrong_arity_is_an_argparse_error():
    with pytest.raises(SystemExit) as exc:
        main(["sonic", "send", "--movement", "1", "0"])
    assert exc.value.code == 2


def test_cli_listen_prints_decoded_states(capsys):
    states = [_state_map(i) for i in range(200)]
    with StatePublisher(LOOPBACK_ANY_PORT) as pub:
        stop = threading.Event()

        def publish():
            for s in states:
                if stop.is_set():
                    return
                pub.publish(s)
                time.sleep(0.01)

        thread = threading.Thread(target=publish, daemon=True)
        thread.start()
        try:
            rc = main(["sonic", "listen", "--endpoint", pub.endpoint, "--count", "3", "--timeout", "5", "--json"])
        finally:
            stop.set()
            thread.join(3.0)
    assert rc == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.strip().splitlines()]
    assert len(lines) == 3
    for line in lines:
        assert line["body_q"] == states[line["index"]]["body_q"]
    assert lines[0]["index"] < lines[1]["index"] < lines[2]["index"]


def test_cli_listen_times_out_without_a_publisher(capsys):
    t0 = time.monotonic()
    rc = main(["sonic", "listen", "--endpoint", f"tcp://127.0.0.1:{_free_port()}", "--count", "1", "--timeout", "0.3"])
    assert rc == 1 and time.monotonic() - t0 < 3.0
    assert "received 0 of 1" in capsys.readouterr().err
