"""Loop metrics: measured rates, period jitter and frame-to-command latency over a sliding window."""
from __future__ import annotations

from collections import deque

import numpy as np

from cyboracket_console.runtime.snapshot import LoopMetrics


class LoopClock:
    """Run times of one loop and compute durations (perf_counter [s]) in a sliding window.

    The rate is measured on the runtime clock: what the pipeline experiences (simulated time in
    simulation; a simulation that cannot keep up with the wall clock shows in the real-time
    factor instead). The jitter is measured on the wall clock when the scheduler is paced to it
    (real time), where a late wake-up is real jitter that the runtime clock would hide; in
    lockstep it is measured on the runtime clock.
    """

    def __init__(self, target_hz: float, window_s: float) -> None:
        self.target_hz = target_hz
        self.window_s = window_s
        self.runs: deque[float] = deque()
        self.walls: deque[float] = deque()
        self.compute_s: deque[float] = deque(maxlen=2000)

    def tick(self, t_s: float, compute_s: float, wall_s: float | None = None) -> None:
        """Record one run at runtime time t_s [s] (and wall time wall_s [s] when paced) that computed for compute_s [s]."""
        self.runs.append(t_s)
        self.compute_s.append(compute_s)
        while self.runs and self.runs[0] < t_s - self.window_s:
            self.runs.popleft()
        if wall_s is not None:
            self.walls.append(wall_s)
            while self.walls and self.walls[0] < wall_s - self.window_s:
                self.walls.popleft()

    def clear(self) -> None:
        """Forget the run times (the clocks they were taken on changed)."""
        self.runs.clear()
        self.walls.clear()

    def rate_hz(self) -> float:
        r = self.runs
        return (len(r) - 1) / (r[-1] - r[0]) if len(r) >= 2 and r[-1] > r[0] else 0.0

    def jitter_ms(self) -> float:
        """Standard deviation of the measured period [ms] (wall clock when paced)."""
        runs = self.walls if len(self.walls) >= 3 else self.runs
        if len(runs) < 3:
            return 0.0
        return float(np.std(np.diff(np.asarray(runs))) * 1e3)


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
