"""Runtime benchmark: achieved loop rates, jitter and frame-to-command latency (median, p99), lockstep and real time.

Latency is measured from a frame's arrival at the runtime (camera latency excluded) to the
publication of the first SONIC planner message after it: the wait for the next command tick
on the runtime clock plus the compute from polling the frame to publishing (perf_counter).
Targets: <= 10 ms median, <= 20 ms p99 on one core. Run pinned: ``taskset -c 0 python benchmarks/runtime.py``.
"""
from __future__ import annotations

import argparse
import logging
import os
import platform
import time

from cyboracket_console.runtime import commands as C
from cyboracket_console.runtime.backends import SimBackend, SimBackendConfig
from cyboracket_console.runtime.loops import Runtime
from pipeline.core import racket_reach_region


def _report(label: str, rt: Runtime, wall_s: float) -> None:
    m = rt.metrics()
    c = m.counters
    print(f"--- {label}: {rt.backend.now_s():.1f} s of sim time in {wall_s:.1f} s wall "
          f"(real-time factor {rt.backend.now_s() / wall_s:.2f}); trials {rt.snapshot().stats.trials}")  # fmt: skip
    for loop in ("perception", "planning", "command"):
        print(f"{loop:>10}: rate {m.rates_hz[loop]:7.2f} Hz (target {m.targets_hz[loop]:.0f}), jitter {m.jitter_ms[loop]:6.3f} ms, "
              f"compute median {c.get(f'{loop}_compute_us_median', 0) / 1e3:6.3f} ms p99 {c.get(f'{loop}_compute_us_p99', 0) / 1e3:6.3f} ms")  # fmt: skip
    wait_med, wait_p99 = m.latency_ms_median or 0.0, m.latency_ms_p99 or 0.0
    comp_med, comp_p99 = c.get("compute_latency_us_median", 0) / 1e3, c.get("compute_latency_us_p99", 0) / 1e3
    print(f"frame->command latency: wait for the command tick median {wait_med:.2f} ms p99 {wait_p99:.2f} ms; "
          f"compute median {comp_med:.2f} ms p99 {comp_p99:.2f} ms; "
          f"total median <= {wait_med + comp_med:.2f} ms, p99 <= {wait_p99 + comp_p99:.2f} ms (targets 10 / 20 ms)")  # fmt: skip


def main(*, launches: int = 4, realtime_s: float = 8.0, perception: str = "noisy", seed: int = 0) -> None:
    """launches: balls in the lockstep run; realtime_s: length of the paced run [s]; perception: truth|noisy."""
    logging.basicConfig(level=logging.WARNING)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"runtime benchmark on {platform.processor() or platform.machine()} ({cores} core(s) usable), "
          f"python {platform.python_version()}, perception {perception}")  # fmt: skip
    backend = SimBackend(SimBackendConfig(perception=perception, seed=seed))
    reach = racket_reach_region(backend.kinematics)
    with Runtime(backend, reach=reach) as rt:
        rt.submit(C.Start())
        rt.submit(C.Launch(preset="standard", count=launches, interval_s=0.5))
        wall0 = time.perf_counter()
        rt.run_until(lambda r: r.snapshot().stats.trials >= launches, launches * 7.0)
        _report("lockstep (as fast as possible)", rt, time.perf_counter() - wall0)
    backend = SimBackend(SimBackendConfig(perception=perception, seed=seed + 1))
    with Runtime(backend, reach=reach, realtime=True) as rt:
        rt.submit(C.Start())
        rt.submit(C.Launch(preset="standard", count=max(1, int(realtime_s / 2.5)), interval_s=0.5))
        wall0 = time.perf_counter()
        rt.start_background()
        time.sleep(realtime_s)
        rt.stop_background()
        _report("real time (paced to the wall clock)", rt, time.perf_counter() - wall0)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--launches", type=int, default=4)
    parser.add_argument("--realtime-s", type=float, default=8.0)
    parser.add_argument("--perception", choices=("truth", "noisy"), default="noisy")
    parser.add_argument("--seed", type=int, default=0)
    a = parser.parse_args()
    main(launches=a.launches, realtime_s=a.realtime_s, perception=a.perception, seed=a.seed)
