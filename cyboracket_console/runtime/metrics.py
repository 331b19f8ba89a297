"""Loop metrics: rates on the runtime and on the wall clock, jitter, compute per loop, frame-to-command latency."""
from __future__ import annotations

from collections import deque

import numpy as np

from cyboracket_console.runtime.snapshot import LoopMetrics

# A loop paced to the wall clock misses its period when its wall-clock rate over the window falls
# more than this fraction below its target (the console's "> 10 % off" mark).
MISS_TOLERANCE = 0.10


class LoopClock:
    """Run times of one loop and its compute durations in a sliding window.

    ``rate_hz`` is measured on the runtime clock: what the pipeline experiences (simulated time in
    simulation, so in lockstep it equals the target by construction). ``wall_rate_hz`` is measured
    on the wall clock (perf_counter [s]): what the machine achieved. The jitter is measured on the
    wall clock when the scheduler is paced to it (real time), where a late wake-up is real jitter
    that the runtime clock would hide; in lockstep it is measured on the runtime clock. A paced loop
    whose wall-clock rate falls short of its target by more than MISS_TOLERANCE ``misses`` its period.
    """

    def __init__(self, target_hz: float, window_s: float) -> None:
        self.target_hz = target_hz
        self.window_s = window_s
        self.runs: deque[float] = deque()
        self.walls: deque[float] = deque()
        self.compute_s: deque[float] = deque(maxlen=2000)
        self.paced = False

    def tick(self, t_s: float, compute_s: float, wall_s: float, *, paced: bool = False) -> None:
        """One run at runtime time t_s [s] that started at wall time wall_s [s] and computed for compute_s [s].

        paced: the scheduler was paced to the wall clock for this run (real time)."""
        if paced != self.paced:
            self.clear()  # the wall-clock series of a lockstep stretch says nothing about pacing
            self.paced = paced
        self.runs.append(t_s)
        self.walls.append(wall_s)
        self.compute_s.append(compute_s)
        while self.runs and self.runs[0] < t_s - self.window_s:
            self.runs.popleft()
        while self.walls and self.walls[0] < wall_s - self.window_s:
            self.walls.popleft()

    def clear(self) -> None:
        """Forget the run times (the clocks they were taken on changed)."""
        self.runs.clear()
        self.walls.clear()

    @staticmethod
    def _rate(times: deque[float]) -> float:
        return (len(times) - 1) / (times[-1] - times[0]) if len(times) >= 2 and times[-1] > times[0] else 0.0

    def rate_hz(self) -> float:
        """Runs per second of runtime clock over the window [Hz]."""
        return self._rate(self.runs)

    def wall_rate_hz(self) -> float:
        """Runs per second of wall clock over the window [Hz] (0 with fewer than two runs)."""
        return self._rate(self.walls)

    def misses_period(self) -> bool:
        """Paced to the wall clock and more than MISS_TOLERANCE below the target rate on it.

        Judges once three runs span at least half a second of wall clock (or the window, if shorter)."""
        w = self.walls
        if not self.paced or len(w) < 3 or w[-1] - w[0] < min(0.5, self.window_s) - 1e-9:
            return False
        return self.wall_rate_hz() < (1.0 - MISS_TOLERANCE) * self.target_hz

    def jitter_ms(self) -> float:
        """Standard deviation of the measured period [ms] (wall clock when paced)."""
        runs = self.walls if self.paced else self.runs
        if len(runs) < 3:
            return 0.0
        return float(np.std(np.diff(np.asarray(runs))) * 1e3)

    def compute_ms(self) -> tuple[float | None, float | None]:
        """Median and p99 of the compute per run [ms] (None before the first run)."""
        if not self.compute_s:
            return None, None
        med, p99 = _median_p99(self.compute_s)
        return med * 1e3, p99 * 1e3


def _median_p99(samples) -> tuple[float, float]:
    """Median and 99th percentile (numpy's linear interpolation) of a non-empty sample series, in one pass."""
    med, p99 = np.percentile(np.fromiter(samples, dtype=float, count=len(samples)), (50.0, 99.0))
    return float(med), float(p99)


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

    def clear_clocks(self) -> None:
        for clock in self.loops.values():
            clock.clear()

    def metrics(self) -> LoopMetrics:
        lat_med, lat_p99 = _median_p99(self.latency_ms) if self.latency_ms else (None, None)
        comp_med, comp_p99 = _median_p99(self.compute_latency_ms) if self.compute_latency_ms else (None, None)
        counters = dict(self.counters)
        compute = {name: loop.compute_ms() for name, loop in self.loops.items()}
        for name, (med, p99) in compute.items():
            if med is not None:
                counters[f"{name}_compute_us_median"] = int(med * 1e3)
                counters[f"{name}_compute_us_p99"] = int(p99 * 1e3)
        if comp_med is not None:
            counters["compute_latency_us_median"] = int(comp_med * 1e3)
            counters["compute_latency_us_p99"] = int(comp_p99 * 1e3)
        return LoopMetrics(
            rates_hz={n: round(lp.rate_hz(), 3) for n, lp in self.loops.items()},
            targets_hz={n: lp.target_hz for n, lp in self.loops.items()},
            jitter_ms={n: round(lp.jitter_ms(), 4) for n, lp in self.loops.items()},
            latency_ms_median=lat_med,
            latency_ms_p99=lat_p99,
            counters=counters,
            real_time_factor=self.real_time_factor,
            wall_rates_hz={n: round(lp.wall_rate_hz(), 3) for n, lp in self.loops.items()},
            compute_ms_median={n: None if med is None else round(med, 4) for n, (med, _) in compute.items()},
            compute_ms_p99={n: None if p99 is None else round(p99, 4) for n, (_, p99) in compute.items()},
            missed_period={n: lp.misses_period() for n, lp in self.loops.items()},
            paced=any(lp.paced for lp in self.loops.values()),
            compute_latency_ms_median=comp_med,
            compute_latency_ms_p99=comp_p99,
        )
