"""Loop metrics: measured rates, period jitter and frame-to-command latency over a sliding window."""
from __future__ import annotations

from collections import deque

import numpy as np

from cyboracket_console.runtime.snapshot import LoopMetrics


class LoopClock:
    """Run times of one loop and compute durations (perf_counter [s]) in a sliding window.

    Run times are taken on the runtime clock in lockstep (simulated time: what the pipeline
    experiences) and on the wall clock in real time, where lateness of the scheduler is real
    jitter that the runtime clock would hide.
    """

    def __init__(self, target_hz: float, window_s: float) -> None:
        self.target_hz = target_hz
        self.window_s = window_s
        self.runs: deque[float] = deque()
        self.compute_s: deque[float] = deque(maxlen=2000)

    def tick(self, t_s: float, compute_s: float) -> None:
        """Record one run at time t_s [s] (clock chosen by the caller) that computed for compute_s [s]."""
        self.runs.append(t_s)
        self.compute_s.append(compute_s)
        while self.runs and self.runs[0] < t_s - self.window_s:
            self.runs.popleft()

    def clear(self) -> None:
        """Forget the run times (the clock they were taken on changed)."""
        self.runs.clear()

    def rate_hz(self) -> float:
        r = self.runs
        return (len(r) - 1) / (r[-1] - r[0]) if len(r) >= 2 and r[-1] > r[0] else 0.0

    def jitter_ms(self) -> float:
        """Standard deviation of the measured period [ms]."""
        if len(self.runs) < 3:
            return 0.0
        return float(np.std(np.diff(np.asarray(self.runs))) * 1e3)


class MetricsTracker:
    """All loops' clocks, the latency samples and the counters; ``metrics()`` freezes them."""

    def __init__(self, targets_hz: dict[str, float], window_s: float) -> None:
        self.loops = {name: LoopClock(hz, window_s) for name, hz in targets_hz.items()}
        self.latency_ms: deque[float] = deque(maxlen=2000)
        self.compute_latency_ms: deque[float] = deque(maxlen=2000)
        self.counters: dict[str, int] = {}
        self.real_time_factor: float | None = None

    def count(self, name: str, n: int = 1) -> None:
        self.counters[name] = self.counters.get(name, 0) + n

    def metrics(self) -> LoopMetrics:
        lat = np.asarray(self.latency_ms)
        comp = np.asarray(self.compute_latency_ms)
        counters = dict(self.counters)
        for name, loop in self.loops.items():
            if loop.compute_s:
                c = np.asarray(loop.compute_s) * 1e6
                counters[f"{name}_compute_us_median"] = int(np.median(c))
                counters[f"{name}_compute_us_p99"] = int(np.percentile(c, 99))
        if comp.size:
            counters["compute_latency_us_median"] = int(np.median(comp) * 1e3)
            counters["compute_latency_us_p99"] = int(np.percentile(comp, 99) * 1e3)
        return LoopMetrics(
            rates_hz={n: round(lp.rate_hz(), 3) for n, lp in self.loops.items()},
            targets_hz={n: lp.target_hz for n, lp in self.loops.items()},
            jitter_ms={n: round(lp.jitter_ms(), 4) for n, lp in self.loops.items()},
            latency_ms_median=float(np.median(lat)) if lat.size else None,
            latency_ms_p99=float(np.percentile(lat, 99)) if lat.size else None,
            counters=counters,
            real_time_factor=self.real_time_factor,
        )
