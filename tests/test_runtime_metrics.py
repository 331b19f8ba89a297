"""Loop metrics on two clocks: the runtime clock's rate equals its target by construction, the wall clock's is what ran."""
import time

import pytest

from cyboracket_console.api.serialize import snapshot_to_telemetry
from cyboracket_console.runtime import commands as C
from cyboracket_console.runtime.backends import SimBackend, SimBackendConfig
from cyboracket_console.runtime.loops import Runtime
from cyboracket_console.runtime.metrics import LoopClock, MetricsTracker
from cyboracket_console.viser_app.panels import StatsPanel


def _run_clock(clock: LoopClock, n: int, sim_period_s: float, wall_period_s: float, *, paced: bool) -> None:
    """n runs on a sim grid of sim_period_s whose wall-clock starts are wall_period_s apart (a fake wall clock)."""
    for k in range(n):
        clock.tick(k * sim_period_s, 1e-3, 100.0 + k * wall_period_s, paced=paced)


def test_a_paced_loop_that_runs_at_half_its_rate_on_the_wall_clock_misses_its_period():
    clock = LoopClock(target_hz=100.0, window_s=2.0)
    _run_clock(clock, 60, 0.01, 0.02, paced=True)  # 100 Hz on the sim grid, every run 20 ms apart on the wall
    assert clock.rate_hz() == pytest.approx(100.0)  # the runtime clock cannot see it
    assert clock.wall_rate_hz() == pytest.approx(50.0)
    assert clock.misses_period()


def test_a_paced_loop_on_time_or_a_lockstep_one_does_not_miss():
    on_time = LoopClock(target_hz=100.0, window_s=2.0)
    _run_clock(on_time, 60, 0.01, 0.0101, paced=True)  # 1 % slow: within the 10 % tolerance
    assert not on_time.misses_period()
    lockstep = LoopClock(target_hz=100.0, window_s=2.0)
    _run_clock(lockstep, 60, 0.01, 0.02, paced=False)  # lockstep is not paced to the wall clock: no period to miss
    assert lockstep.wall_rate_hz() == pytest.approx(50.0) and not lockstep.misses_period()
    assert lockstep.jitter_ms() == pytest.approx(0.0, abs=1e-9)  # jitter on the runtime clock in lockstep


def test_no_verdict_before_half_a_second_of_runs():
    clock = LoopClock(target_hz=100.0, window_s=2.0)
    _run_clock(clock, 10, 0.01, 0.03, paced=True)  # 0.27 s of wall clock
    assert not clock.misses_period()


def test_the_frozen_metrics_carry_wall_rates_compute_and_the_miss_flag():
    tracker = MetricsTracker({"command": 100.0, "planning": 50.0}, window_s=2.0)
    for k in range(60):
        tracker.loops["command"].tick(k * 0.01, 0.004, 5.0 + k * 0.02, paced=True)
        tracker.loops["planning"].tick(k * 0.02, 0.002, 5.0 + k * 0.02, paced=True)
    m = tracker.metrics()
    assert m.paced
    assert m.rates_hz["command"] == pytest.approx(100.0) and m.wall_rates_hz["command"] == pytest.approx(50.0)
    assert m.missed_period == {"command": True, "planning": False}
    assert m.compute_ms_median["command"] == pytest.approx(4.0) and m.compute_ms_p99["planning"] == pytest.approx(2.0)


def test_a_slowed_command_loop_is_marked_in_real_time_while_its_sim_rate_reads_on_target(reach):
    """Injected: every command run takes 30 ms longer, so at most ~33 runs a wall second against 100."""
    backend = SimBackend(SimBackendConfig(perception="truth", seed=0))
    with Runtime(backend, reach=reach, realtime=True) as rt:
        rt.faults.set("slow_loop", loop="command", delay_s=0.03)
        rt.submit(C.Start())
        rt.start_background()
        deadline = time.monotonic() + 60.0  # bounded wait, not a timing assertion
        while not rt.metrics().missed_period.get("command") and time.monotonic() < deadline:
            time.sleep(0.05)
        rt.stop_background()
        snap = rt.snapshot()
    m = snap.metrics
    assert m.paced and m.missed_period["command"]
    assert m.wall_rates_hz["command"] < 0.9 * 100.0
    assert m.rates_hz["command"] == pytest.approx(100.0, rel=0.05)  # the simulated clock keeps its grid
    # What the operator sees: /api/telemetry's frame and the console's loop line mark it.
    frame = snapshot_to_telemetry(snap)
    assert frame["missed"]["command"] is True and frame["paced"] is True
    assert frame["wall_rates"]["command"] < 90.0 and frame["compute_p99"]["command"] >= 30.0
    assert "Hz wall, **misses its period**" in StatsPanel.render(snap)


def test_lockstep_metrics_are_not_paced_and_mark_nothing(reach):
    backend = SimBackend(SimBackendConfig(perception="truth", seed=0))
    with Runtime(backend, reach=reach) as rt:
        rt.faults.set("slow_loop", loop="command", delay_s=0.005)
        rt.submit(C.Start())
        rt.run_for(0.6)
        m = rt.metrics()
    assert not m.paced and not any(m.missed_period.values())
    assert m.wall_rates_hz["command"] < m.rates_hz["command"]  # 5 ms a run: slower than 100 Hz on the wall clock
