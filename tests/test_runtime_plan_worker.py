"""Re-planning off the command loop: a fork plans what the core would, the handover is whole, and a slow plan holds no command tick."""
import queue
import threading
import time

import numpy as np
import pytest

from cyboracket_console.runtime import commands as C
from cyboracket_console.runtime.backends import SimBackend, SimBackendConfig
from cyboracket_console.runtime.loops import Runtime
from cyboracket_console.runtime.plan_worker import PlanWorker, adopt, fork_for_planning
from cyboracket_console.runtime.snapshot import SessionState
from pipeline.config import PipelineConfig
from pipeline.core import PipelineCore, plan_summary
from pipeline.frames import GRAVITY_MPS2

WAIT_S = 60.0  # bounded waits for a loaded machine; nothing here is timed


def _pelvis() -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (0.0, 0.0, 0.793)
    return T


def _fed_core(reach) -> PipelineCore:
    """A core that saw 12 frames (60 Hz) of a ball lobbed at the robot from 9 m (gravity only, no noise):
    its hit-plane crossing lies in reach, so the plan is valid."""
    core = PipelineCore(PipelineConfig(), reach)
    p0, v0 = np.array([9.0, -0.5, 1.2]), np.array([-10.0, 0.0, 2.0])
    for k in range(12):
        t = k / 60.0
        core.perceive(t, p0 + v0 * t + 0.5 * np.array([0.0, 0.0, -GRAVITY_MPS2]) * t**2, np.eye(3) * 1e-4)
    return core


def test_a_fork_plans_what_the_core_would_and_the_core_is_untouched_until_the_handover(reach):
    direct, forked = _fed_core(reach), _fed_core(reach)
    t, T = 12 / 60.0, _pelvis()
    expected = direct.plan(t, T)
    assert expected.plan.valid
    filter_before = forked.filter.estimate()
    fork = fork_for_planning(forked, t, T)
    cycle = fork.plan(t, T)
    # Planning on the fork wrote nothing the command loop reads.
    assert forked.last_plan is None and forked.planner.current is None and forked.planner.fallback is None
    np.testing.assert_array_equal(forked.filter.estimate().x, filter_before.x)
    adopt(forked, fork, cycle)
    assert forked.last_plan is cycle and forked.planner is fork.planner
    np.testing.assert_equal(plan_summary(cycle.plan), plan_summary(expected.plan))
    np.testing.assert_equal(plan_summary(forked.planner.current), plan_summary(direct.planner.current))
    np.testing.assert_equal(plan_summary(forked.planner.fallback), plan_summary(direct.planner.fallback))


def test_the_worker_drops_a_plan_made_before_an_invalidation(reach):
    core, worker = _fed_core(reach), PlanWorker()
    try:
        assert worker.submit(core, 0.2, _pelvis(), None)
        assert not worker.submit(core, 0.21, _pelvis(), None)  # one plan at a time
        assert worker.wait_idle(WAIT_S)
        assert not worker.submit(core, 0.22, _pelvis(), None)  # the finished one must be taken first
        assert worker.take().cycle.t_s == 0.2 and worker.take() is None
        assert worker.submit(core, 0.3, _pelvis(), None)
        worker.invalidate()  # e.g. a new ball while it plans
        assert worker.wait_idle(WAIT_S)
        assert worker.take() is None and not worker.busy
    finally:
        worker.close()


class _Gate:
    """Holds every plan made after ``armed`` right after it was made (a slow replan), until the test releases it."""

    def __init__(self) -> None:
        self.armed = False
        self.held: queue.Queue = queue.Queue()

    def hold(self, core, cycle) -> None:
        if self.armed:
            release = threading.Event()
            self.held.put((core, cycle, release))
            release.wait(WAIT_S)


class _GatedCore(PipelineCore):
    def __init__(self, config, reach, gate: _Gate) -> None:
        super().__init__(config, reach)
        self.gate = gate

    def plan(self, t_s, T_world_pelvis, *, invalid_reason=None):
        cycle = super().plan(t_s, T_world_pelvis, invalid_reason=invalid_reason)
        self.gate.hold(self, cycle)
        return cycle


def _published(rt) -> int:
    return rt.metrics().counters.get("published", 0)


def _wait(predicate) -> bool:
    deadline = time.monotonic() + WAIT_S
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def test_in_real_time_a_slow_plan_holds_no_command_tick_and_is_handed_over_whole(reach):
    gate = _Gate()
    config = PipelineConfig()
    backend = SimBackend(SimBackendConfig(perception="truth", seed=0))
    rt = Runtime(backend, config, core=_GatedCore(config, reach, gate), realtime=True)
    releases = []
    try:
        rt.submit(C.Start())
        rt.start_background()
        assert _wait(lambda: rt.snapshot().state == SessionState.RUNNING and _published(rt) > 5)
        gate.armed = True
        fork1, cycle1, release1 = gate.held.get(timeout=WAIT_S)
        releases.append(release1)
        # Made but not handed over: the command loop's core shows neither the plan nor the planner it updated.
        assert rt.core.last_plan is not cycle1 and rt.core.planner is not fork1.planner
        n0 = _published(rt)
        assert _wait(lambda: _published(rt) >= n0 + 20), "command ticks stopped while a plan was being made"
        assert rt.metrics().counters.get("plans_skipped_busy", 0) >= 1  # due plans wait for the one in flight
        release1.set()
        fork2, cycle2, release2 = gate.held.get(timeout=WAIT_S)  # the next plan starts after the handover
        releases.append(release2)
        assert rt.core.last_plan is cycle1 and rt.core.planner is fork1.planner  # both, together
        assert fork2.planner is not fork1.planner and fork2.last_plan is cycle2
        # A state change while cycle2 is made: it planned for a swing that is no more and is dropped.
        rt.submit(C.Stop())
        assert _wait(lambda: rt.snapshot().state == SessionState.STOPPED)
        release2.set()
        _, _, release3 = gate.held.get(timeout=WAIT_S)
        releases.append(release3)
        assert rt.core.last_plan is cycle1 and rt.core.planner is fork1.planner
    finally:
        gate.armed = False
        for release in releases:
            release.set()
        rt.close()
    assert not rt.errors


def test_lockstep_plans_inside_the_tick_on_the_core_itself(reach):
    gate = _Gate()
    config = PipelineConfig()
    backend = SimBackend(SimBackendConfig(perception="truth", seed=0))
    with Runtime(backend, config, core=_GatedCore(config, reach, gate)) as rt:
        rt.submit(C.Start())
        rt.run_for(0.3)
        assert rt.core.last_plan.t_s == pytest.approx(0.3)  # planned at its own due time, not one later
        assert "plans_handed_over" not in rt.metrics().counters and not rt.steps.plan_worker.busy


class _FailingCore(PipelineCore):
    def plan(self, t_s, T_world_pelvis, *, invalid_reason=None):
        raise FloatingPointError("planner blew up")


def test_an_exception_in_the_workers_plan_is_a_planning_fault_with_a_safe_stop(reach):
    config = PipelineConfig()
    backend = SimBackend(SimBackendConfig(perception="truth", seed=0))
    with Runtime(backend, config, core=_FailingCore(config, reach), realtime=True) as rt:
        rt.submit(C.Start())
        rt.start_background()
        assert _wait(lambda: rt.snapshot().state == SessionState.FAULT)
        rt.stop_background()
        snap = rt.snapshot()
    assert any("planning loop" in e and "planner blew up" in e for e in snap.errors)
    assert snap.metrics.counters["planning_errors"] >= 1
    assert rt.background_running is False
