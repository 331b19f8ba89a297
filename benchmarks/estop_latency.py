"""E-STOP latency: from the HTTP request to SONIC's stop command seen on a tap of the planner port, idle and under a request flood.

The stack is the one a real robot meets: the runtime on the g1 backend, its SONIC bridge bound on
a free loopback port, `python -m sim.executor_process` in SONIC's deploy role (robot state over
ZMQ, no camera), and the HTTP API served by uvicorn. A tap process subscribes to the planner port
like SONIC's deploy does and stamps every `command` message with stop=1 on CLOCK_MONOTONIC (one
clock for every process on the machine). Each trial: POST /api/start, wait until running, POST
/api/estop and time it from just before the request to the stop on the tap, then clear the e-stop.

The flood: `--flood-clients` processes (no token, loopback only) send PUT /api/params with
`--flood-mb` MB bodies, half announced by Content-Length and half chunked, back to back, each
bounded by `--flood-requests` requests and by the benchmark's own duration. Target: p99 < 100 ms.

    python benchmarks/estop_latency.py                 # 60 idle + 60 flooded trials, 3 clients x 8.5 MB
"""
from __future__ import annotations

import argparse
import logging
import os
import platform
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---------------------------------------------------------------- helper processes (spawned: no forked threads)
def _tap(planner_port: int, stops, ready, done) -> None:
    """SUB on the planner port: put the CLOCK_MONOTONIC time of every command message with stop=1."""
    import zmq

    from pipeline.sonic.protocol import COMMAND_TOPIC, decode_command

    ctx = zmq.Context()
    sub = ctx.socket(zmq.SUB)
    sub.connect(f"tcp://127.0.0.1:{planner_port}")
    sub.setsockopt(zmq.SUBSCRIBE, COMMAND_TOPIC)
    ready.set()
    try:
        while not done.is_set():
            if not sub.poll(100):
                continue
            data = sub.recv()
            t = time.monotonic()
            try:
                if decode_command(data).stop:
                    stops.put(t)
            except ValueError:
                continue
    finally:
        sub.close(0)
        ctx.term()


def _flooder(api_port: int, body_mb: float, max_requests: int, max_s: float, rate_hz: float, chunked_every: int,
             done, counts) -> None:  # fmt: skip
    """Large PUT /api/params bodies until `done`, max_requests or max_s: what issue 13 measured.

    rate_hz: requests started per second (0: back to back, as fast as this client can go)
    """
    t_end = time.monotonic() + max_s
    next_t = time.monotonic()
    body_len = int(body_mb * 1e6)
    prefix = b'{"values": {"hit_height": "'
    suffix = b'"}}'
    filler = b"9" * 65536
    sent = answered = 0
    while not done.is_set() and sent < max_requests and time.monotonic() < t_end:
        if rate_hz > 0:
            next_t += 1.0 / rate_hz
            done.wait(max(0.0, next_t - time.monotonic()))
        chunked = chunked_every > 0 and sent % chunked_every == chunked_every - 1
        head = f"PUT /api/params HTTP/1.1\r\nHost: 127.0.0.1:{api_port}\r\nContent-Type: application/json\r\n"
        head += "Transfer-Encoding: chunked\r\n\r\n" if chunked else f"Content-Length: {body_len}\r\n\r\n"
        sent += 1
        try:
            with socket.create_connection(("127.0.0.1", api_port), timeout=30) as s:
                s.sendall(head.encode())
                remaining = body_len - len(prefix) - len(suffix)
                parts = [prefix]
                while remaining > 0:
                    parts.append(filler[:remaining])
                    remaining -= len(parts[-1])
                parts.append(suffix)
                for part in parts:
                    s.sendall(f"{len(part):x}\r\n".encode() + part + b"\r\n" if chunked else part)
                if chunked:
                    s.sendall(b"0\r\n\r\n")
                s.recv(4096)
                answered += 1
        except OSError:  # the server answered early (413/401) and closed: the body was never read
            answered += 1
    counts.put((sent, answered, done.is_set()))


# ---------------------------------------------------------------- the benchmark
def _post(port: int, path: str) -> int:
    import http.client

    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    try:
        conn.request("POST", path, body=b"{}", headers={"Content-Type": "application/json"})
        return conn.getresponse().status
    finally:
        conn.close()


def _wait(predicate, timeout_s: float) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def _percentile(values: list[float], q: float) -> float:
    s = sorted(values)
    k = min(len(s) - 1, max(0, int(round(q / 100.0 * (len(s) - 1)))))
    return s[k]


def _trials(label: str, n: int, runtime, api_port: int, stops) -> list[float]:
    import queue

    from cyboracket_console.runtime.snapshot import SessionState

    latencies, http_ms = [], []
    for i in range(n):
        if _post(api_port, "/api/start") != 200 or not _wait(lambda: runtime.snapshot().state == SessionState.RUNNING, 10.0):
            raise RuntimeError(f"{label} trial {i}: the session did not start: {runtime.snapshot().errors[-3:]}")
        time.sleep(0.3)  # streaming, as in a session
        while True:  # forget the stops of earlier trials
            try:
                stops.get_nowait()
            except queue.Empty:
                break
        t0 = time.monotonic()
        status = _post(api_port, "/api/estop")
        http_ms.append((time.monotonic() - t0) * 1e3)
        if status != 200:
            raise RuntimeError(f"{label} trial {i}: e-stop answered {status}")
        try:
            t_stop = stops.get(timeout=10.0)
        except queue.Empty:
            raise RuntimeError(f"{label} trial {i}: no stop command on the tap within 10 s") from None
        latencies.append((t_stop - t0) * 1e3)
        _post(api_port, "/api/estop/clear")
        _wait(lambda: runtime.snapshot().state == SessionState.STOPPED, 5.0)
    print(f"{label:>6}: {n} e-stops, request -> stop on the tap: median {_percentile(latencies, 50):7.1f} ms, "
          f"p99 {_percentile(latencies, 99):7.1f} ms, max {max(latencies):7.1f} ms "
          f"(HTTP reply median {_percentile(http_ms, 50):.1f} ms; load average {os.getloadavg()[0]:.1f})")  # fmt: skip
    return latencies


def main(*, trials: int = 60, flood_clients: int = 3, flood_mb: float = 8.5, flood_requests: int = 100_000,
         flood_max_s: float = 180.0, flood_rate_hz: float = 0.0, chunked_every: int = 2) -> int:
    """trials: e-stops per phase; flood_clients: flooding processes; flood_mb: body size [MB];
    flood_requests / flood_max_s: caps per flooding process [requests, s]; flood_rate_hz: requests
    per second per client (0: back to back); chunked_every: every n-th flood request is chunked (0: none)."""
    import multiprocessing as mp

    from cyboracket_console.api import ApiConfig, create_app
    from cyboracket_console.api.server import ApiServer
    from cyboracket_console.runtime.backends import G1Backend, G1BackendConfig
    from cyboracket_console.runtime.loops import Runtime
    from pipeline.config import PipelineConfig, WatchdogConfig

    logging.basicConfig(level=logging.ERROR)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"E-STOP latency, {platform.node()} ({cores} cores), python {platform.python_version()}, {time.strftime('%Y-%m-%d')}")
    planner, state, camera, api_port = (_free_port() for _ in range(4))
    ctx = mp.get_context("spawn")
    stops, counts = ctx.Queue(), ctx.Queue()
    tap_ready, done, flood_done = ctx.Event(), ctx.Event(), ctx.Event()
    tap = ctx.Process(target=_tap, args=(planner, stops, tap_ready, done), daemon=True)
    tap.start()
    executor = subprocess.Popen(
        [sys.executable, "-m", "sim.executor_process", "--zmq-host", "127.0.0.1", "--zmq-port", str(planner),
         "--state-port", str(state), "--no-camera", "--launch-period", "0", "--duration", "900"],
        cwd=ROOT, env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")},
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    runtime = api = None
    flooders = []
    try:
        backend = G1Backend(G1BackendConfig(sonic_host="127.0.0.1", planner_port=planner, state_port=state, camera="zmq",
                                            camera_endpoint=f"tcp://127.0.0.1:{camera}"))  # fmt: skip
        # No camera here (nothing to plan); a shared 2-core machine may pause the simulator for a second.
        config = PipelineConfig(watchdog=WatchdogConfig(state_stale_s=2.0, bridge_stale_s=2.0, camera_stale_s=3600.0))
        runtime = Runtime(backend, config, realtime=True)
        if not _wait(lambda: backend.robot_state() is not None, 60.0) or not tap_ready.wait(30.0):
            raise RuntimeError("no robot state from the simulator process, or the tap did not start")
        runtime.start_background()
        api = ApiServer(create_app(runtime, ApiConfig(port=api_port)), "127.0.0.1", api_port).start()
        idle = _trials("idle", trials, runtime, api_port, stops)
        flooders = [ctx.Process(target=_flooder, args=(api_port, flood_mb, flood_requests, flood_max_s, flood_rate_hz, chunked_every, flood_done,
                                      counts),
                                daemon=True) for _ in range(flood_clients)]  # fmt: skip
        for p in flooders:
            p.start()
        time.sleep(2.0)  # the flood under way
        t_flood = time.monotonic()
        flood = _trials("flood", trials, runtime, api_port, stops)
        flood_s = time.monotonic() - t_flood + 2.0
        flood_done.set()
        for p in flooders:
            p.join(timeout=60)
        sent = answered = lasted = 0
        while not counts.empty():
            s, a, to_the_end = counts.get()
            sent, answered, lasted = sent + s, answered + a, lasted + int(to_the_end)
        pace = f"{flood_rate_hz:g}/s each" if flood_rate_hz > 0 else "back to back"
        print(f"flood: {flood_clients} clients x {flood_mb:g} MB bodies ({pace}, every {chunked_every}. chunked) for {flood_s:.0f} s, "
              f"{sent} requests sent ({sent / flood_s:.0f}/s), {answered} answered or cut short by the server; "
              f"{lasted} of {flood_clients} clients flooded until the last e-stop")  # fmt: skip
        print(f"load average over the last minute at the end: {os.getloadavg()[0]:.1f} on {cores} cores")
        worst = _percentile(idle + flood, 99)
        print(f"target p99 < 100 ms: {'met' if worst < 100.0 else 'NOT met'} (p99 over both phases {worst:.1f} ms)")
        return 0 if worst < 100.0 else 1
    finally:
        flood_done.set()
        done.set()
        for p in flooders:
            if p.is_alive():
                p.terminate()
        if api is not None:
            api.stop()
        if runtime is not None:
            runtime.close()
        executor.terminate()
        try:
            executor.wait(timeout=10)
        except subprocess.TimeoutExpired:
            executor.kill()
        tap.join(timeout=5)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=60)
    parser.add_argument("--flood-clients", type=int, default=3)
    parser.add_argument("--flood-mb", type=float, default=8.5)
    parser.add_argument("--flood-requests", type=int, default=100_000)
    parser.add_argument("--flood-max-s", type=float, default=180.0)
    parser.add_argument("--flood-rate", type=float, default=0.0, help="requests/s per flooding client (0: back to back)")
    parser.add_argument("--chunked-every", type=int, default=2)
    a = parser.parse_args()
    sys.exit(main(trials=a.trials, flood_clients=a.flood_clients, flood_mb=a.flood_mb, flood_requests=a.flood_requests,
                  flood_max_s=a.flood_max_s, flood_rate_hz=a.flood_rate, chunked_every=a.chunked_every))
