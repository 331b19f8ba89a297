"""The g1 backend end to end against the simulator running as a separate process in SONIC's deploy role.

The process subscribes to our planner/command topics, publishes g1_debug and streams its head
camera over ZMQ, so the bytes are those a real robot would exchange. Free high ports on
127.0.0.1, bounded waits, the process killed by the `simulator` fixture whatever the test did.
"""
import os
import socket
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest

from cyboracket_console.runtime import commands as C
from cyboracket_console.runtime.backends import G1Backend, G1BackendConfig
from cyboracket_console.runtime.loops import Runtime
from cyboracket_console.runtime.snapshot import SessionState
from pipeline.config import PipelineConfig, WatchdogConfig
from pipeline.core import PipelineCore
from pipeline.estimation.robot_state import RobotStateConfig

pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class NoBallFrontend:
    """Stands in for the perception front end (no detector weights in CI): frames arrive, no ball is found."""

    def __init__(self):
        self.frames = []

    def reset(self):
        pass

    def process(self, frame, T_world_camera):
        self.frames.append((frame, np.array(T_world_camera)))
        return SimpleNamespace(measurement=None, tracked=None)


class SimulatorProcesses:
    """Starts ``sim.executor_process`` on free ports in SONIC's deploy role and owns what must be torn down."""

    def __init__(self) -> None:
        self._procs: list[subprocess.Popen] = []
        self._runtimes: list[Runtime] = []

    def start(self, *args: str) -> tuple[subprocess.Popen, SimpleNamespace]:
        """The process with ``args`` after its ports; returns it and its ports (planner, state, camera)."""
        ports = SimpleNamespace(planner=_free_port(), state=_free_port(), camera=_free_port())
        env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        proc = subprocess.Popen(
            [sys.executable, "-m", "sim.executor_process", "--zmq-host", "127.0.0.1", "--zmq-port", str(ports.planner),
             "--state-port", str(ports.state), "--camera-port", str(ports.camera), *args],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        )  # fmt: skip
        self._procs.append(proc)
        return proc, ports

    def own(self, runtime: Runtime) -> Runtime:
        """Close ``runtime`` at teardown, before the processes are killed."""
        self._runtimes.append(runtime)
        return runtime

    def close(self) -> None:
        for runtime in self._runtimes:
            runtime.close()
        for proc in self._procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)


@pytest.fixture
def simulator():
    """The simulator process(es) of a test, killed (and the runtimes on them closed) whatever the test did."""
    procs = SimulatorProcesses()
    try:
        yield procs
    finally:
        procs.close()


def _wait(predicate, timeout_s):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def test_g1_backend_against_the_simulator_process(tmp_path, simulator):
    import msgpack
    import zmq

    truth = _free_port()
    # The data path is under test: the robot starts on the ready spot (0, 0.6), which the backend's estimator is
    # told is the session's start spot, and stands (the ideal executor's feet slide, so leg odometry could not
    # follow it walking; the walking estimate is tested in tests/test_robot_state.py).
    proc, ports = simulator.start("--launch-period", "0", "--duration", "60", "--executor", "ideal", "--start-y", "0.6",
                                  "--truth-port", str(truth))  # fmt: skip
    planner, state, camera = ports.planner, ports.state, ports.camera
    ctx = zmq.Context()
    truth_sub = ctx.socket(zmq.SUB)
    truth_sub.setsockopt(zmq.LINGER, 0)
    truth_sub.setsockopt(zmq.SUBSCRIBE, b"sim_truth")
    truth_sub.connect(f"tcp://127.0.0.1:{truth}")
    latest_truth = {}

    def poll_truth() -> dict:
        while truth_sub.poll(0):
            latest_truth.update(msgpack.unpackb(truth_sub.recv()[len(b"sim_truth"):]))
        return latest_truth

    try:
        _check_g1_backend_against(proc, planner, state, camera, poll_truth, tmp_path, simulator)
    finally:
        truth_sub.close(0)
        ctx.term()


def _check_g1_backend_against(proc, planner, state, camera, poll_truth, tmp_path, simulator) -> None:
    backend = G1Backend(G1BackendConfig(sonic_host="127.0.0.1", planner_port=planner, state_port=state, camera="zmq",
                                        camera_endpoint=f"tcp://127.0.0.1:{camera}",
                                        robot_state=RobotStateConfig(start_y_m=0.6)))  # fmt: skip
    frontend = NoBallFrontend()
    # The simulator renders its camera in software on a shared CI core that may be loaded (load averages
    # of 10+ on 2 cores were seen): a starved process pauses for seconds. This test is about the data
    # path, not speed, so the staleness limits are generous and every wait is bounded, never timed.
    config = PipelineConfig(watchdog=WatchdogConfig(state_stale_s=10.0, bridge_stale_s=10.0, camera_stale_s=2.0))
    core = PipelineCore.for_kinematics(backend.kinematics, config, frontend=frontend)
    runtime = simulator.own(Runtime(backend, config, realtime=True, core=core, record_path=tmp_path / "g1.mcap"))
    assert _wait(lambda: backend.robot_state() is not None, 60.0), "no g1_debug state from the simulator process"
    runtime.submit(C.Start())
    runtime.start_background()
    assert _wait(lambda: len(frontend.frames) >= 5, 60.0), "no camera frames arrived"

    # The command loop keeps publishing to the robot on its clock (counted, not timed: the rate on a
    # quiet machine is a benchmark figure) and the bridge streams them without a send error.
    def published() -> int:
        return runtime.snapshot().metrics.counters.get("published", 0)

    published_0, sent_0 = published(), backend.bridge.stats().sent
    assert _wait(lambda: published() >= published_0 + 50, 60.0), "the command loop stopped publishing"
    assert _wait(lambda: backend.bridge.stats().sent >= sent_0 + 25, 60.0), "the bridge stopped streaming"
    snap = runtime.snapshot()
    assert snap.state == SessionState.RUNNING, snap.errors
    assert snap.metrics.counters.get("publish_errors", 0) == 0 and backend.bridge.stats().errors == 0

    # The estimate (IMU attitude, leg kinematics over the flat floor, FK of the measured joints) puts the camera
    # where the simulator rendered it from; the frame's header carries no pose, the truth comes on a side topic.
    assert "T_world_camera" not in frontend.frames[-1][0].metadata and "T_world_camera_sim" not in frontend.frames[-1][0].metadata

    def settled() -> bool:
        recent = frontend.frames[-8:]
        p_fk = np.array([T[:3, 3] for _, T in recent])
        return len(recent) == 8 and bool(np.ptp(p_fk, axis=0).max() < 0.003) and "T_world_camera" in poll_truth()

    assert _wait(settled, 60.0), "the simulated robot never stood still"
    _, T_est = frontend.frames[-1]
    T_sim = np.asarray(poll_truth()["T_world_camera"]).reshape(4, 4)
    np.testing.assert_allclose(T_est[:3, 3], T_sim[:3, 3], atol=0.03)
    angle = np.degrees(np.arccos(np.clip((np.trace(T_est[:3, :3].T @ T_sim[:3, :3]) - 1) / 2, -1, 1)))
    assert angle <= 0.5, angle
    assert "base_pos_world" not in backend.state.latest().raw

    # Our planner bytes reached the deploy: it reports the VR targets we stream.
    sent = backend.bridge.target.vr_position
    assert _wait(lambda: len(backend.state.latest().raw.get("vr_3point_position", [])) == 9, 30.0)
    np.testing.assert_allclose(backend.state.latest().raw["vr_3point_position"], sent, atol=0.05)

    # Losing the robot: the state goes stale and the runtime safe-stops into FAULT, visibly.
    proc.kill()
    proc.wait(60)  # a loaded machine took over 10 s to reap the killed simulator (its renderer's memory)
    assert _wait(lambda: runtime.snapshot().state == SessionState.FAULT, 60.0)  # state_stale_s after the kill
    assert any("robot state stale" in e for e in runtime.snapshot().errors)
    runtime.close()
    # The session recording has the g1_debug stream the estimate came from (calibrate-executor reads it).
    from cyboracket_console.runtime.recording import load_session

    debug = list(load_session(tmp_path / "g1.mcap").messages("/sonic/g1_debug"))
    assert len(debug) >= 5 and {"base_quat", "base_ang_vel", "body_q", "body_dq"} <= set(debug[-1].data)
    assert "base_pos_world" not in debug[-1].data


def test_the_console_runtime_plans_from_the_g1_cameras_rendered_frames(tmp_path, simulator):
    """The console as commands/console.py builds it (--backend g1 --camera zmq), against the simulator
    process with its camera on: Start through the API, a ball from the process's machine, and a plan
    in /api/state made from rendered frames through the core's perception front end."""
    from fastapi.testclient import TestClient

    from cyboracket_console.api import ApiConfig, create_app
    from cyboracket_console.cli import build_parser
    from cyboracket_console.commands.console import _build_runtime

    _, ports = simulator.start("--launch-period", "2.5", "--duration", "90")
    planner, state, camera = ports.planner, ports.state, ports.camera
    args = build_parser().parse_args(
        ["console", "--backend", "g1", "--camera", "zmq", "--sonic-host", "127.0.0.1", "--planner-port", str(planner),
         "--state-port", str(state), "--camera-port", str(camera), "--no-record", "--no-open"])  # fmt: skip
    # The simulator renders its camera in software and the detector runs beside it on shared CI cores
    # (load averages of 15 on 2 cores were seen): allow pauses of seconds, this test is about the data path.
    config = PipelineConfig(watchdog=WatchdogConfig(state_stale_s=5.0, bridge_stale_s=5.0, camera_stale_s=2.0))
    runtime = simulator.own(_build_runtime(args, config))
    runtime.start_background()
    client = TestClient(create_app(runtime, ApiConfig(sessions_dir=tmp_path)), base_url="http://127.0.0.1:8000",
                        headers={"Content-Type": "application/json"})  # fmt: skip
    assert _wait(lambda: runtime.backend.robot_state() is not None, 30.0), "no g1_debug state from the simulator"
    r = client.post("/api/start")
    assert r.status_code == 200, r.text

    seen = {}

    def planned() -> bool:
        # A ball estimate (its only source here is the frames), its prediction and the plan made on it.
        s = client.get("/api/state").json()
        if s["state"] == "fault":  # the simulator starved of CPU for seconds: start again, as an operator would
            client.post("/api/start")
            return False
        if s["state"] == "running" and s["ball"] is not None and s["prediction"] is not None \
                and s["plan"]["t_plan_s"] is not None:  # a planning cycle ran on it (plan is always an object)
            seen.update(s)
            return True
        return False

    assert _wait(planned, 60.0), (runtime.snapshot().errors, runtime.metrics().counters)
    assert seen["plan"]["t_plan_s"] > 0 and len(seen["prediction"]["trajectory_world"]) > 1
    assert 0.0 < seen["ball"]["p_world"][0] < 30.0  # a ball in front of the robot, on the court
    c = runtime.metrics().counters
    assert c.get("ekf_initialised", 0) >= 1 and c["frames"] > c.get("frames_without_measurement", 0)
    assert not any("front end" in e for e in runtime.snapshot().errors)
