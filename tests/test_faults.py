"""Fault injection: each fault ends in graceful degradation or a safe stop, never a crash, and the recording stays readable."""
import pytest

from cyboracket_console.runtime import commands as C
from cyboracket_console.runtime.backends import SimBackend, SimBackendConfig
from cyboracket_console.runtime.faults import FaultError, FaultInjector
from cyboracket_console.runtime.loops import Runtime
from cyboracket_console.runtime.recording import load_session
from cyboracket_console.runtime.snapshot import SessionState

P0, V0 = (18.0, -0.3, 1.0), (-12.5, 0.0, 2.5)


@pytest.fixture
def runtime(reach, tmp_path):
    rt = Runtime(SimBackend(SimBackendConfig(perception="noisy")), reach=reach, record_path=tmp_path / "f.mcap")
    rt.submit(C.Start())
    rt.submit(C.Launch(p_world=P0, v_world=V0))
    rt.run_for(0.8)  # the ball is in flight (x ~ 8 m) and tracked
    assert rt.core.filter.initialised
    yield rt
    rt.close()
    rec = load_session(tmp_path / "f.mcap")  # intact and readable after every fault
    assert not rec.truncated and rec.messages("/session")


def test_camera_drop_invalidates_the_plan_without_stopping(runtime):
    runtime.faults.set("camera_drop")
    runtime.run_for(0.6)
    s = runtime.snapshot()
    assert s.state == SessionState.RUNNING
    assert s.plans.current is not None and not s.plans.current.valid
    assert any("camera stale" in r for r in s.plans.current.reasons)
    assert s.metrics.counters["plans_invalidated_camera_stale"] > 0
    runtime.faults.clear()
    runtime.run_for(0.1)
    assert runtime.snapshot().state == SessionState.RUNNING


def test_nan_depth_is_dropped_and_counted(runtime):
    before = runtime.metrics().counters.get("ekf_updated", 0)
    runtime.faults.set("nan_depth")
    runtime.run_for(0.2)
    c = runtime.metrics().counters
    assert c["measurements_dropped_nonfinite"] >= 8
    assert c.get("ekf_updated", 0) == before  # nothing non-finite reached the filter
    assert runtime.snapshot().state == SessionState.RUNNING


def test_zero_depth_gives_no_measurement(runtime):
    before = runtime.metrics().counters.get("frames_without_measurement", 0)
    runtime.faults.set("zero_depth")
    runtime.run_for(0.2)
    assert runtime.metrics().counters["frames_without_measurement"] >= before + 8
    assert runtime.snapshot().state == SessionState.RUNNING


def test_burst_of_false_detections_is_gated(runtime):
    runtime.faults.set("false_detections", count=3, spread_m=2.0, frames=6)
    runtime.run_for(0.3)
    s = runtime.snapshot()
    assert s.metrics.counters["ekf_gated"] >= 10  # most of the 18 outliers fail the Mahalanobis gate
    assert s.state == SessionState.RUNNING
    assert len(s.ball.rejected_world) > 0


def test_sonic_link_lost_then_restored(runtime):
    runtime.faults.set("sonic_link_lost")
    runtime.run_for(1.0)
    s = runtime.snapshot()
    assert s.state == SessionState.FAULT
    assert any("stale" in e for e in s.errors)
    runtime.faults.clear("sonic_link_lost")
    runtime.submit(C.Start())
    runtime.run_for(0.3)
    assert runtime.snapshot().state == SessionState.RUNNING


def test_exception_in_planning_is_a_visible_fault_with_safe_stop(runtime):
    runtime.faults.set("loop_exception", loop="planning")
    runtime.run_for(0.1)
    s = runtime.snapshot()
    assert s.state == SessionState.FAULT
    assert any("planning loop" in e and "InjectedFault" in e for e in s.errors)
    assert runtime.backend.executor.active.mode == 0  # the hold message was sent
    runtime.run_for(0.2)  # the scheduler survives the fault
    assert runtime.snapshot().t_s > s.t_s


def test_unknown_fault_name():
    with pytest.raises(FaultError, match="camera_drop"):
        FaultInjector().set("meteor")
