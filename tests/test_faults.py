"""Fault injection: each fault ends in graceful degradation or a safe stop, never a crash, and the recording stays readable."""
import time

import pytest

from cyboracket_console.runtime import commands as C
from cyboracket_console.runtime.backends import SimBackend, SimBackendConfig
from cyboracket_console.runtime.faults import FaultError, FaultInjector
from cyboracket_console.runtime.loops import Runtime
from cyboracket_console.runtime.recording import load_session
from cyboracket_console.runtime.snapshot import SessionState

P0, V0 = (18.0, -0.3, 1.0), (-12.5, 0.0, 2.5)


@pytest.fixture
def runtime(reach, tmp_path):
    rt = Runtime(SimBackend(SimBackendConfig(perception="noisy")), reach=reach, record_path=tmp_path / "f.mcap")
    rt.submit(C.Start())
    rt.submit(C.Launch(p_world=P0, v_world=V0))
    rt.run_for(0.6)  # the ball is in flight (x ~ 10.5 m, before its bounce at ~0.75 s) and tracked
    assert rt.core.filter.initialised
    yield rt
    rt.close()
    rec = load_session(tmp_path / "f.mcap")  # intact and readable after every fault
    assert not rec.truncated and rec.messages("/session")


def test_camera_drop_invalidates_the_plan_without_stopping(runtime):
    runtime.faults.set("camera_drop")
    runtime.run_for(0.6)
    s = runtime.snapshot()
    assert s.state == SessionState.RUNNING
    assert s.plans.current is not None and not s.plans.current.valid
    assert any("camera stale" in r for r in s.plans.current.reasons)
    assert s.metrics.counters["plans_invalidated_camera_stale"] > 0
    runtime.faults.clear()
    runtime.run_for(0.1)
    assert runtime.snapshot().state == SessionState.RUNNING


def test_nan_depth_is_dropped_and_counted(runtime):
    before = runtime.metrics().counters.get("ekf_updated", 0)
    runtime.faults.set("nan_depth")
    runtime.run_for(0.2)
    c = runtime.metrics().counters
    assert c["measurements_dropped_nonfinite"] >= 8
    assert c.get("ekf_updated", 0) == before  # nothing non-finite reached the filter
    assert runtime.snapshot().state == SessionState.RUNNING


def test_zero_depth_gives_no_measurement(runtime):
    before = runtime.metrics().counters.get("frames_without_measurement", 0)
    runtime.faults.set("zero_depth")
    runtime.run_for(0.2)
    assert runtime.metrics().counters["frames_without_measurement"] >= before + 8
    assert runtime.snapshot().state == SessionState.RUNNING


def test_burst_of_false_detections_is_gated(runtime):
    runtime.faults.set("false_detections", count=3, spread_m=2.0, frames=6)
    runtime.run_for(0.3)
    s = runtime.snapshot()
    assert s.metrics.counters["ekf_gated"] >= 10  # most of the 18 outliers fail the Mahalanobis gate
    assert s.state == SessionState.RUNNING
    assert len(s.ball.rejected_world) > 0


def test_sonic_link_lost_then_restored(runtime):
    runtime.faults.set("sonic_link_lost")
    runtime.run_for(1.0)
    s = runtime.snapshot()
    assert s.state == SessionState.FAULT
    assert any("stale" in e for e in s.errors)
    runtime.faults.clear("sonic_link_lost")
    runtime.submit(C.Start())
    runtime.run_for(0.3)
    assert runtime.snapshot().state == SessionState.RUNNING


def test_exception_in_planning_is_a_visible_fault_with_safe_stop(runtime):
    runtime.faults.set("loop_exception", loop="planning")
    runtime.run_for(0.1)
    s = runtime.snapshot()
    assert s.state == SessionState.FAULT
    assert any("planning loop" in e and "InjectedFault" in e for e in s.errors)
    assert runtime.backend.executor.active.mode == 0  # the hold message was sent
    runtime.run_for(0.2)  # the scheduler survives the fault
    assert runtime.snapshot().t_s > s.t_s


def test_unknown_fault_name():
    with pytest.raises(FaultError, match="camera_drop"):
        FaultInjector().set("meteor")


# ----------------------------------------------------------------------------- the stop path on a real link
import math  # noqa: E402

import numpy as np  # noqa: E402

from cyboracket_console.runtime.backends import G1Backend, G1BackendConfig  # noqa: E402
from pipeline.estimation.robot_state import RobotStateConfig  # noqa: E402
from pipeline.config import PipelineConfig, WatchdogConfig  # noqa: E402
from tests.fake_sonic import FakeSonicState, PlannerTap, free_port, standing_state, wait_for  # noqa: E402


class NoFramesCamera:
    """A camera source that delivers nothing (the stop path does not depend on frames)."""

    def start(self):
        pass

    def read(self, timeout_s):
        return None

    def stop(self):
        pass


@pytest.fixture
def g1_session(reach):
    """G1Backend against a fake SONIC state stream, running in real time, with a tap on its planner port."""
    planner, state = free_port(), free_port()
    sonic = FakeSonicState(state)
    start = RobotStateConfig(start_x_m=-3.0, start_y_m=2.0)  # the session starts away from the ready spot
    backend = G1Backend(G1BackendConfig(sonic_host="127.0.0.1", planner_port=planner, state_port=state, robot_state=start),
                        camera_source=NoFramesCamera())  # fmt: skip
    tap = PlannerTap(planner)
    config = PipelineConfig(watchdog=WatchdogConfig(state_stale_s=0.5, camera_stale_s=0.25, grace_s=0.3))
    rt = Runtime(backend, config, reach=reach, realtime=True)
    try:
        assert wait_for(lambda: backend.robot_state() is not None, 10.0), "no state from the fake SONIC"
        rt.start_background()
        rt.submit(C.Start())
        assert wait_for(lambda: rt.snapshot().state == SessionState.RUNNING, 2.0)
        # The robot stands 3.6 m from its ready spot: the pipeline walks it back (a moving mode).
        assert wait_for(lambda: tap.moving_after(0.0), 5.0), "no moving-mode planner message before the fault"
        yield rt, sonic, tap
    finally:
        rt.close()
        tap.close()
        sonic.close()


@pytest.mark.parametrize(
    "poison",
    [{"body_q": [math.nan] * 29}, {"base_quat": [0.0, 0.0, 0.0, 0.0]}, {"base_quat": [math.nan, 0.0, 0.0, 1.0]},
     {"body_q": [1e300] + [0.0] * 28}],
    ids=["nan_q", "zero_quat", "nan_quat", "huge_q"],
)  # fmt: skip
def test_a_poisoned_state_stream_ends_in_a_safe_stop_with_nothing_moving_on_the_wire(g1_session, poison):
    rt, sonic, tap = g1_session
    t_poison = time.monotonic()
    sonic.state = {**standing_state(), **poison}
    t_fault = wait_for(lambda: rt.snapshot().state == SessionState.FAULT, 5.0)
    assert t_fault is not None, rt.snapshot().errors
    assert any("robot state stale" in e for e in rt.snapshot().errors)
    time.sleep(1.0)
    assert tap.moving_after(t_fault + 0.1) == []
    assert tap.stops_after(t_poison), "SONIC's stop command never left the bridge"
    assert rt.backend.state.decode_errors > 20  # every poisoned message was counted and dropped
    assert not any("safe stop" in e for e in rt.snapshot().errors)  # the stop path completed


def test_estop_after_a_poisoned_state_sends_only_the_stop_sequence(g1_session):
    rt, sonic, tap = g1_session
    sonic.state = {**standing_state(), "body_q": [math.nan] * 29}
    t_estop = time.monotonic()
    rt.submit(C.EStop(reason="test"))
    assert wait_for(lambda: rt.snapshot().state == SessionState.ESTOPPED, 2.0)
    time.sleep(1.0)
    assert tap.moving_after(t_estop + 0.1) == []
    assert tap.stops_after(t_estop)
    late = [m for t, kind, m in tap.snapshot() if kind == "planner" and t > t_estop + 0.1]
    assert all(m.mode == 0 and not np.any(m.movement) for m in late)  # only the hold, if anything


class BrokenKinematics:
    """Forward kinematics that fails on demand (a model bug, a NaN the decoder missed)."""

    def __init__(self, kinematics):
        self._kin = kinematics
        self.q_lower, self.q_upper = kinematics.q_lower, kinematics.q_upper
        self.broken = False

    def T_pelvis_camera(self, q, mount):
        if self.broken:
            raise ValueError("injected FK failure")
        return self._kin.T_pelvis_camera(q, mount)

    def frame_pose(self, q, frame):
        if self.broken:
            raise ValueError("injected FK failure")
        return self._kin.frame_pose(q, frame)

    def __getattr__(self, name):  # the rest of the model as it is
        return getattr(self._kin, name)


def test_the_stop_path_survives_a_failing_robot_state(reach):
    """Even when forward kinematics raises on every state, the hold and SONIC's stop go out."""
    from pipeline.kinematics.g1 import G1Kinematics
    from sim.g1_model import resolve_g1_mjcf

    planner, state = free_port(), free_port()
    sonic = FakeSonicState(state)
    kin = BrokenKinematics(G1Kinematics.from_mjcf(resolve_g1_mjcf(None).path))
    backend = G1Backend(G1BackendConfig(sonic_host="127.0.0.1", planner_port=planner, state_port=state),
                        camera_source=NoFramesCamera(), kinematics=kin)  # fmt: skip
    tap = PlannerTap(planner)
    rt = Runtime(backend, PipelineConfig(watchdog=WatchdogConfig(grace_s=0.3)), reach=reach, realtime=True)
    try:
        assert wait_for(lambda: backend.robot_state() is not None, 10.0)
        rt.start_background()
        rt.submit(C.Start())
        assert wait_for(lambda: rt.snapshot().state == SessionState.RUNNING, 2.0)
        assert wait_for(lambda: tap.moving_after(0.0), 5.0)
        kin.broken = True
        t_fault = wait_for(lambda: rt.snapshot().state == SessionState.FAULT, 5.0)
        assert t_fault is not None
        time.sleep(0.8)
        assert tap.moving_after(t_fault + 0.1) == []
        assert tap.stops_after(t_fault - 1.0)
        assert backend.state_errors > 0
        # The hold faces where the robot faced in its last good state (+x here), never a default guess.
        hold = [m for t, kind, m in tap.snapshot() if kind == "planner" and t > t_fault + 0.1]
        assert all(np.allclose(m.facing, [1.0, 0.0, 0.0], atol=1e-6) for m in hold)
    finally:
        rt.close()
        tap.close()
        sonic.close()


# ----------------------------------------------------------------------------- start, stop and the launch queue
def test_start_is_refused_without_a_fresh_robot_state(reach):
    """A dead or stale state link: Start is refused with the reason and no start command leaves the bridge."""
    from fastapi.testclient import TestClient

    from cyboracket_console.api import ApiConfig, create_app
    from cyboracket_console.runtime.loops import RuntimeCommandError

    planner, state = free_port(), free_port()
    backend = G1Backend(G1BackendConfig(sonic_host="127.0.0.1", planner_port=planner, state_port=state),
                        camera_source=NoFramesCamera())  # fmt: skip
    tap = PlannerTap(planner)
    sonic = None
    rt = Runtime(backend, reach=reach, realtime=True)
    try:
        rt.start_background()
        with pytest.raises(RuntimeCommandError, match="no fresh robot state \\(none received"):
            rt.submit(C.Start())
        client = TestClient(create_app(rt, ApiConfig()), base_url="http://127.0.0.1:8000",
                            headers={"Content-Type": "application/json"})  # fmt: skip
        r = client.post("/api/start")
        assert r.status_code == 409 and "no fresh robot state" in r.json()["detail"]
        # A link that was up and went silent: the newest state is older than the stale limit.
        sonic = FakeSonicState(state)
        assert wait_for(lambda: backend.robot_state() is not None, 10.0)
        sonic.state = None
        time.sleep(rt.config.watchdog.state_stale_s + 0.2)
        r = client.post("/api/start")
        assert r.status_code == 409 and "s old" in r.json()["detail"]
        time.sleep(0.2)
        assert rt.snapshot().state == SessionState.IDLE
        assert not [m for _, kind, m in tap.snapshot() if kind == "command" and m.start]
        assert tap.moving_after(0.0) == []
    finally:
        rt.close()
        tap.close()
        if sonic is not None:
            sonic.close()


def test_start_answers_the_runtime_verdict_not_the_queueing(reach):
    """Start queued behind a switch to a robot with no state link: the verdict (409 + reason) is the answer."""
    from fastapi.testclient import TestClient

    from cyboracket_console.api import ApiConfig, create_app
    from cyboracket_console.runtime.backends import make_backend_factory

    config = PipelineConfig()
    rt = Runtime(SimBackend(SimBackendConfig(), config), config, reach=reach, realtime=True,
                 backend_factory=make_backend_factory(config))  # fmt: skip
    try:
        rt.start_background()
        client = TestClient(create_app(rt, ApiConfig()), base_url="http://127.0.0.1:8000",
                            headers={"Content-Type": "application/json"})  # fmt: skip
        r = client.post("/api/start")
        assert r.status_code == 200 and r.json()["detail"]["verdict"] == "state running"
        switch = rt.submit(C.SwitchBackend(kind="g1", sonic_host="127.0.0.1", planner_port=free_port(),
                                           state_port=free_port(), camera="zmq"))  # fmt: skip
        start = rt.submit(C.Start())  # queued behind the switch: judged when applied
        assert switch.wait(20.0) and switch.ok, switch.detail
        assert start.wait(5.0) and not start.ok and "no fresh robot state" in start.detail
        assert rt.snapshot().state == SessionState.IDLE and rt.snapshot().backend == "g1"
    finally:
        rt.close()


def test_estop_and_stop_clear_the_launch_queue(runtime):
    runtime.submit(C.Launch(preset="easy", count=8, interval_s=0.5))
    runtime.run_for(0.1)
    assert runtime.backend.queued_launches == 8
    runtime.submit(C.EStop(reason="test"))
    assert runtime.backend.queued_launches == 0
    trials = runtime.snapshot().stats.trials
    runtime.run_for(7.0)  # the ball in flight may still be judged; nothing queued fires while e-stopped
    assert runtime.snapshot().stats.trials <= trials + 1
    runtime.submit(C.ClearEStop())
    runtime.run_for(0.01)
    runtime.submit(C.Start())
    runtime.submit(C.Launch(preset="easy", count=3, interval_s=0.5))
    runtime.run_for(0.05)
    assert runtime.backend.queued_launches > 0
    runtime.submit(C.Stop())
    runtime.run_for(0.05)
    assert runtime.backend.queued_launches == 0


def test_the_launch_queue_is_bounded(runtime):
    from cyboracket_console.runtime.loops import RuntimeCommandError

    bound = runtime.backend.max_queued_launches
    runtime.submit(C.Launch(preset="easy", count=bound, interval_s=0.5))
    runtime.run_for(0.05)
    with pytest.raises(RuntimeCommandError, match="launch queue full"):
        runtime.submit(C.Launch(preset="easy", count=1))
    assert runtime.backend.queued_launches <= bound


# ----------------------------------------------------------------------------- malformed camera frames
def test_camera_frames_with_a_bad_capture_time_are_dropped_and_counted():
    import msgpack
    import zmq

    from cyboracket_console.runtime.backends import ZmqRgbdSource

    port = free_port()
    ctx = zmq.Context()
    pub = ctx.socket(zmq.PUB)
    pub.setsockopt(zmq.LINGER, 0)
    pub.bind(f"tcp://127.0.0.1:{port}")
    source = ZmqRgbdSource(f"tcp://127.0.0.1:{port}")
    source.start()
    w, h = 8, 6

    def frame(t_s):
        header = msgpack.packb({"t_s": t_s, "width": w, "height": h, "fx": 5.0, "fy": 5.0, "cx": 4.0, "cy": 3.0})
        return [b"head_rgbd", header, bytes(w * h * 3), np.zeros((h, w), np.float32).tobytes()]

    try:
        got = None
        deadline = time.monotonic() + 5.0
        while got is None and time.monotonic() < deadline:  # slow joiner: the bad ones first, then a good one
            for t_s in ("soon", math.nan, math.inf, None):
                pub.send_multipart(frame(t_s))
            pub.send_multipart(frame(1.25))
            for _ in range(5):
                got = source.read(0.05) or got
        assert got is not None and got.t_s == 1.25
        assert source.decode_errors >= 4
    finally:
        source.stop()
        pub.close(0)
        ctx.term()


# ----------------------------------------------------------------------------- signals
@pytest.mark.slow
def test_sigterm_is_a_safe_stop_with_sonic_stop_and_a_finished_recording(tmp_path):
    """`cyboracket run --backend g1` killed by SIGTERM (systemd, docker stop) stops as on Ctrl-C."""
    import os
    import signal
    import subprocess
    import sys

    planner, state = free_port(), free_port()
    sonic = FakeSonicState(state)
    tap = PlannerTap(planner)
    record = tmp_path / "g1.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "cyboracket_console", "run", "--backend", "g1", "--camera", "zmq",
         "--camera-endpoint", f"tcp://127.0.0.1:{free_port()}", "--sonic-host", "127.0.0.1",
         "--planner-port", str(planner), "--state-port", str(state), "--record", str(record)],
        env={**os.environ}, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        assert wait_for(lambda: tap.moving_after(0.0), 60.0, poll_s=0.05), "the session never commanded motion"
        t_term = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(20.0)
        assert rc == 0, proc.stderr.read().decode()[-2000:]
        assert tap.stops_after(t_term), "no SONIC stop command after SIGTERM"
        time.sleep(0.3)
        assert tap.moving_after(t_term + 0.5) == []
        rec = load_session(record)
        assert not rec.truncated
        assert any(m.data["event"] == "closed" for m in rec.messages("/session"))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        tap.close()
        sonic.close()


@pytest.mark.slow
def test_sigterm_stops_the_console_like_ctrl_c(tmp_path):
    """`cyboracket console` under systemd or docker: SIGTERM ends it with exit 0 and a finished recording."""
    import os
    import signal
    import subprocess
    import sys
    import urllib.request

    api_port, port = free_port(), free_port()
    sessions = tmp_path / "sessions"
    proc = subprocess.Popen(
        [sys.executable, "-m", "cyboracket_console", "console", "--no-open", "--port", str(port), "--api-port",
         str(api_port), "--sessions-dir", str(sessions), "--params-dir", str(tmp_path / "params")],
        env={**os.environ}, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path,
    )  # fmt: skip

    def running() -> bool:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{api_port}/api/state", timeout=2) as r:
                return b'"running"' in r.read()
        except OSError:
            return False

    try:
        assert wait_for(running, 90.0, poll_s=0.5), "the console never came up"
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 0, err.decode()[-2000:]
        assert b"safe stop" in out
        (record,) = sessions.glob("*.mcap")
        rec = load_session(record)
        assert not rec.truncated
        events = [m.data for m in rec.messages("/session")]
        assert any(e["event"] == "closed" for e in events)
        assert any(e["event"] == "state" and e["state"] == "stopped" for e in events)  # the safe stop ran
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
