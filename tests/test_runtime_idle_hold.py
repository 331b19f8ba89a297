"""In real time the simulated world holds while the session is idle (before Start) or paused: the robot stands,
nothing is commanded, and an idle console does not spend a core stepping MuJoCo; snapshots keep coming."""
from __future__ import annotations

import time

from cyboracket_console.runtime import commands as C
from cyboracket_console.runtime.backends import SimBackend, SimBackendConfig
from cyboracket_console.runtime.loops import Runtime
from cyboracket_console.runtime.snapshot import SessionState


def _wait(predicate, timeout_s: float = 60.0) -> None:
    deadline = time.time() + timeout_s  # generous: no rate is asserted, only that it happens
    while not predicate():
        assert time.time() < deadline
        time.sleep(0.01)


def test_the_simulation_holds_while_idle_and_runs_once_started():
    backend = SimBackend(SimBackendConfig(perception="truth", executor="ideal"))
    with Runtime(backend, realtime=True) as rt:
        t0 = backend.now_s()
        rt.start_background()
        seq0 = rt.snapshot().seq
        _wait(lambda: rt.snapshot().seq >= seq0 + 5)  # the console and the API still get snapshots
        time.sleep(0.3)
        assert rt.snapshot().state == SessionState.IDLE and backend.now_s() == t0
        rt.submit(C.Start())
        _wait(lambda: backend.now_s() > t0 + 0.2)
        assert rt.snapshot().state == SessionState.RUNNING
        rt.submit(C.Stop())
        _wait(lambda: rt.snapshot().state == SessionState.STOPPED)
        t_stop = backend.now_s()
        _wait(lambda: backend.now_s() > t_stop + 0.2)  # after a stop the robot's braking is still simulated
