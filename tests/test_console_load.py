"""Load: several telemetry and console clients at once; what is asserted does not depend on machine speed.

The snapshots advance in simulated time, one tick at a time, under the test's control: every
telemetry client must receive every snapshot sequence number, in order, once; a stalled client
must not hold up the others; the 3D console draws every snapshot and every viewer gets its
update. Throughput on the wall clock (Hz per client) is a benchmark: benchmarks/console_load.py.
"""
from __future__ import annotations

import json
import threading
import time

import pytest

from cyboracket_console.runtime import commands as cmd
from cyboracket_console.runtime.snapshot import SessionState
from tests.console_stack import free_port
from tests.fakes_runtime import FakeRuntime

N_TELEMETRY_CLIENTS = 5
N_CONSOLE_CLIENTS = 2
N_STEPS = 40
# Only a guard against a hang: a client that has not seen a published snapshot after this long
# fails the test; on any machine each step takes milliseconds.
DELIVERY_TIMEOUT_S = 20.0


class SteppedRuntime(FakeRuntime):
    """FakeRuntime without its loop thread: the test advances simulated time one tick per call."""

    def step_once(self) -> int:
        self._drain()
        if self._state == SessionState.RUNNING:
            self._t_s += 1.0 / self.rate_hz
            self._step()
        self._snapshot = self._build()
        return self._snapshot.seq


class TelemetryClient(threading.Thread):
    """Reads every frame and records (seq, t); `stalled` connects and then never reads."""

    def __init__(self, url: str, stalled: bool = False) -> None:
        super().__init__(daemon=True)
        self.url, self.stalled = url, stalled
        self.frames: list[tuple[int, float]] = []
        self.errors: list[str] = []
        self.connected = threading.Event()
        self.stop = threading.Event()

    def run(self) -> None:
        from websockets.sync.client import connect

        try:
            with connect(self.url, open_timeout=10) as ws:
                self.connected.set()
                while not self.stop.is_set():
                    if self.stalled:
                        self.stop.wait(0.1)
                        continue
                    try:
                        frame = json.loads(ws.recv(timeout=0.2))
                    except TimeoutError:
                        continue
                    self.frames.append((frame["seq"], frame["t"]))
        except Exception as exc:  # asserted on below
            self.errors.append(repr(exc))


class ConsoleClient(threading.Thread):
    """A viser WebSocket client that counts the messages it receives."""

    def __init__(self, url: str) -> None:
        super().__init__(daemon=True)
        self.url = url
        self.n_messages = 0
        self.errors: list[str] = []
        self.stop = threading.Event()

    def run(self) -> None:
        import viser
        from websockets.sync.client import connect

        try:
            # viser accepts clients that name its version in the subprotocol, like its web client does
            with connect(self.url, open_timeout=10, max_size=None, subprotocols=[f"viser-v{viser.__version__}"]) as ws:
                while not self.stop.is_set():
                    try:
                        ws.recv(timeout=0.2)
                    except TimeoutError:
                        continue
                    self.n_messages += 1
        except Exception as exc:
            self.errors.append(repr(exc))


def _wait(condition, what: str) -> None:
    deadline = time.monotonic() + DELIVERY_TIMEOUT_S
    while not condition():
        assert time.monotonic() < deadline, f"not delivered within {DELIVERY_TIMEOUT_S} s: {what}"
        time.sleep(0.002)


@pytest.fixture
def stack(tmp_path):
    from cyboracket_console.api import ApiConfig, create_app
    from cyboracket_console.api.server import ApiServer
    from cyboracket_console.viser_app.app import ConsoleApp, ConsoleConfig
    from sim.scene import SceneConfig, build_scene

    runtime = SteppedRuntime(rate_hz=60.0, backend="sim")
    runtime.submit(cmd.Start())
    runtime.submit(cmd.Launch(p_world=(12.0, 0.0, 1.2), v_world=(-12.0, 0.0, 2.0)))
    runtime.step_once()
    # The scene is drawn by the test (draw_once), not by the console's own thread.
    console = ConsoleApp(runtime, ConsoleConfig(port=free_port(), params_dir=tmp_path / "params", sessions_dir=tmp_path / "sessions"),
                         mj_model=build_scene(SceneConfig())[0])  # fmt: skip
    port = free_port()
    api = ApiServer(create_app(runtime, ApiConfig(sessions_dir=tmp_path / "sessions", telemetry_hz=60.0)), "127.0.0.1", port).start()
    try:
        yield runtime, console, f"ws://127.0.0.1:{port}/api/telemetry", console.url.replace("http://", "ws://")
    finally:
        api.stop()
        console.stop()


def test_every_client_gets_every_snapshot_and_none_starves_another(stack):
    runtime, console, telemetry_url, console_url = stack
    stalled = TelemetryClient(telemetry_url, stalled=True)
    readers = [TelemetryClient(telemetry_url) for _ in range(N_TELEMETRY_CLIENTS)]
    viewers = [ConsoleClient(console_url) for _ in range(N_CONSOLE_CLIENTS)]
    threads = [stalled, *readers, *viewers]
    for t in threads:
        t.start()
    try:
        assert stalled.connected.wait(10.0)
        published = [(runtime.snapshot().seq, round(runtime.snapshot().t_s, 3))]
        _wait(lambda: all(r.frames and r.frames[-1][0] == published[0][0] for r in readers), "the first snapshot")
        console.draw_once()
        _wait(lambda: all(v.n_messages > 0 for v in viewers), "the initial scene")
        for _ in range(N_STEPS):
            seq = runtime.step_once()
            snap = runtime.snapshot()
            published.append((seq, round(snap.t_s, 3)))
            before = [v.n_messages for v in viewers]
            console.draw_once()
            assert console.scene.last_seq == seq  # the scene drew this snapshot
            _wait(lambda: all(r.frames and r.frames[-1][0] == seq for r in readers), f"snapshot {seq} to every telemetry client")
            _wait(lambda: all(v.n_messages > n for v, n in zip(viewers, before)), f"the scene of snapshot {seq} to every viewer")
    finally:
        for t in threads:
            t.stop.set()
        for t in threads:
            t.join(timeout=5)
    for t in threads:
        assert not t.errors, t.errors
    # Exactly the published sequence, in order, once each, stamped with its simulated time (1/60 s apart).
    for r in readers:
        assert r.frames == published
    assert published[-1][1] - published[0][1] == pytest.approx(N_STEPS / 60.0, abs=2e-3)
    assert runtime.snapshot().ball is not None  # the ball was in flight: the viewers' updates carried it


@pytest.mark.slow
def test_real_runtime_keeps_its_simulated_rates_with_clients_attached(tmp_path):
    """The real runtime on the simulation with 5 telemetry and 2 console clients: its loops keep their rates
    in simulated time, every client receives frames in sequence order without repeats, nothing errors."""
    from tests.console_stack import console_stack

    with console_stack(tmp_path, runtime_kind="sim") as (runtime, console, api_url, console_url):
        runtime.submit(cmd.Launch(preset="standard", count=2, interval_s=1.5))
        readers = [TelemetryClient(api_url.replace("http://", "ws://") + "/api/telemetry") for _ in range(N_TELEMETRY_CLIENTS)]
        viewers = [ConsoleClient(console_url.replace("http://", "ws://")) for _ in range(N_CONSOLE_CLIENTS)]
        for t in (*readers, *viewers):
            t.start()
        t_sim_0 = runtime.snapshot().t_s
        # Wait for simulated time, not wall time: 3 s of simulation, however long the machine takes.
        deadline = time.monotonic() + 120.0
        while runtime.snapshot().t_s - t_sim_0 < 3.0:
            assert time.monotonic() < deadline, "the simulation did not advance"
            time.sleep(0.05)
        metrics = runtime.metrics()
        for t in (*readers, *viewers):
            t.stop.set()
        for t in (*readers, *viewers):
            t.join(timeout=10)
    for t in (*readers, *viewers):
        assert not t.errors, t.errors
    for name, target in metrics.targets_hz.items():
        rate = metrics.rates_hz.get(name)
        assert rate is not None and abs(rate - target) <= 0.1 * target, f"{name}: {rate} Hz vs target {target} Hz (simulated time)"
    for r in readers:
        seqs = [s for s, _ in r.frames]
        assert len(seqs) >= 2 and all(b > a for a, b in zip(seqs, seqs[1:]))  # in order, no repeats
        assert all(tb >= ta for (_, ta), (_, tb) in zip(r.frames, r.frames[1:]))
    assert all(v.n_messages > 0 for v in viewers), "console clients got no scene messages"
    assert console.frames_drawn > 0 and console.draw_errors == 0
