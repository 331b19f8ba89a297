"""Load: several telemetry and console clients at once must not drag the runtime's loops off their rates."""
from __future__ import annotations

import json
import threading
import time

import pytest

N_TELEMETRY_CLIENTS = 5
N_CONSOLE_CLIENTS = 2
MEASURE_S = 4.0

pytestmark = pytest.mark.slow


def _telemetry_client(url: str, stop: threading.Event, frames: list, errors: list) -> None:
    from websockets.sync.client import connect

    try:
        with connect(url, open_timeout=10) as ws:
            while not stop.is_set():
                frames.append(json.loads(ws.recv(timeout=5)))
    except Exception as exc:  # recorded and asserted on below
        errors.append(repr(exc))


def _console_client(url: str, stop: threading.Event, n_messages: list, errors: list) -> None:
    from websockets.sync.client import connect

    try:
        import viser

        # viser accepts clients that name its version in the subprotocol, like its web client does
        with connect(url, open_timeout=10, max_size=None, subprotocols=[f"viser-v{viser.__version__}"]) as ws:
            while not stop.is_set():
                ws.recv(timeout=5)
                n_messages[0] += 1
    except TimeoutError:
        pass  # a quiet scene sends nothing for a while
    except Exception as exc:
        errors.append(repr(exc))


def test_loop_rates_hold_under_concurrent_clients(tmp_path):
    from cyboracket_console.api import ApiConfig
    from cyboracket_console.runtime import commands as cmd
    from tests.console_stack import console_stack

    with console_stack(tmp_path, runtime_kind="sim") as (runtime, console, api_url, console_url):
        runtime.submit(cmd.Launch(preset="standard", count=3, interval_s=2.0))
        stop = threading.Event()
        frames = [[] for _ in range(N_TELEMETRY_CLIENTS)]
        viser_msgs = [[0] for _ in range(N_CONSOLE_CLIENTS)]
        errors: list = []
        ws_url = api_url.replace("http://", "ws://") + "/api/telemetry"
        threads = [threading.Thread(target=_telemetry_client, args=(ws_url, stop, f, errors)) for f in frames]
        threads += [threading.Thread(target=_console_client, args=(console_url.replace("http://", "ws://"), stop, m, errors))
                    for m in viser_msgs]  # fmt: skip
        for t in threads:
            t.start()
        time.sleep(1.0)  # clients connected and the scene streaming
        n0 = [len(f) for f in frames]
        t0 = time.perf_counter()
        time.sleep(MEASURE_S)
        elapsed = time.perf_counter() - t0
        metrics = runtime.metrics()
        n1 = [len(f) for f in frames]
        stop.set()
        for t in threads:
            t.join(timeout=10)
        assert not errors, errors
        for name, target in metrics.targets_hz.items():
            rate = metrics.rates_hz.get(name)
            assert rate is not None and abs(rate - target) <= 0.1 * target, f"{name}: {rate} Hz vs target {target} Hz"
        telemetry_hz = min(b - a for a, b in zip(n0, n1)) / elapsed
        # Every client keeps getting telemetry: at least half the configured push rate (a client that
        # starves the others, e.g. by a blocking send, cuts it to a few Hz). The margin is for a loaded
        # 2-core CI machine, where 5 clients, the simulation and the scene share the cores (15.0 Hz seen).
        push_hz = ApiConfig().telemetry_hz
        assert telemetry_hz >= 0.5 * push_hz, f"telemetry reached only {telemetry_hz:.1f} Hz per client (push rate {push_hz} Hz)"
        assert all(m[0] > 0 for m in viser_msgs), "console clients got no scene messages"
        assert console.frames_drawn > 0 and console.draw_errors == 0
