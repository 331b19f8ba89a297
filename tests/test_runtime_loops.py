"""Runtime loops in lockstep: nominal rates on simulated time, determinism, command validation, e-stop from every state, snapshots."""
import threading
import time

import numpy as np
import pytest

from cyboracket_console.params import ParamError
from cyboracket_console.runtime import commands as C
from cyboracket_console.runtime.backends import SimBackend, SimBackendConfig
from cyboracket_console.runtime.loops import Runtime, RuntimeCommandError
from cyboracket_console.runtime.snapshot import SessionState

# A ball from the far baseline at 13 m/s that bounces around x = 5 m, aimed at the robot's right.
P0, V0 = (18.0, -0.3, 1.0), (-12.5, 0.0, 2.5)


def make_runtime(reach, tmp_path=None, perception="noisy", seed=0, realtime=False):
    backend = SimBackend(SimBackendConfig(perception=perception, seed=seed))
    return Runtime(backend, reach=reach, record_path=None if tmp_path is None else tmp_path / "s.mcap", realtime=realtime)


def test_loops_run_at_their_nominal_rates_on_sim_time(reach):
    with make_runtime(reach) as rt:
        rt.submit(C.Start())
        rt.run_for(2.0)
        m = rt.metrics()
        assert m.rates_hz["command"] == pytest.approx(100.0, rel=0.01)
        assert m.rates_hz["planning"] == pytest.approx(50.0, rel=0.01)
        assert m.jitter_ms["command"] < 0.01  # lockstep: exact periods
        assert m.counters["published"] == pytest.approx(200, abs=2)
        assert rt.snapshot().t_s == pytest.approx(2.0, abs=1e-6)


def test_real_time_jitter_is_measured_on_the_wall_clock(reach):
    """Paced to wall time, the scheduler's lateness is real jitter (rates stay on the runtime clock)."""
    with make_runtime(reach, realtime=True) as rt:
        rt.submit(C.Start())
        rt.start_background()
        try:
            time.sleep(2.5)
            m = rt.metrics()
        finally:
            rt.stop_background()
    assert m.rates_hz["command"] == pytest.approx(100.0, rel=0.15)
    assert m.rates_hz["planning"] == pytest.approx(50.0, rel=0.15)
    # Sleeping threads never wake exactly on time: a wall-clock jitter of exactly 0 means the
    # runtime clock (the scheduled due times) was measured instead.
    assert m.jitter_ms["command"] > 0.0


def test_a_launched_ball_is_tracked_and_reaches_a_verdict(reach, tmp_path):
    with make_runtime(reach, tmp_path) as rt:
        rt.submit(C.Start())
        rt.submit(C.Launch(p_world=P0, v_world=V0))
        assert rt.run_until(lambda r: r.snapshot().stats.trials == 1, 6.0)
        s = rt.snapshot()
        m = s.metrics
        assert m.rates_hz["perception"] == pytest.approx(60.0, rel=0.05)  # the camera rate
        assert m.counters["ekf_updated"] > 20
        # Frame-to-command latency on sim time: the frame waits at most one command period (10 ms).
        assert 0.0 <= m.latency_ms_median <= 10.0 + 1e-6
        assert s.stats.last_outcome["outcome"] in ("return", "hit", "no_valid_plan", "late", "swung_and_missed", "into_net", "out")
        assert s.state == SessionState.RUNNING and not s.errors


def test_lockstep_is_deterministic(reach):
    def session():
        with make_runtime(reach, seed=3) as rt:
            rt.submit(C.Start())
            rt.submit(C.Launch(p_world=P0, v_world=V0))
            rt.run_for(1.6)
            s = rt.snapshot()
            return s.ball.p_world, [e["to_phase"] for e in s.swing.events], s.metrics.counters["ekf_updated"]

    a, b = session(), session()
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1:] == b[1:]


def test_submit_rejects_invalid_commands_at_once(reach):
    with make_runtime(reach) as rt:
        with pytest.raises(ParamError, match="unknown parameter"):
            rt.submit(C.SetParams(values={"nope": 1.0}))
        with pytest.raises(ParamError, match="outside"):
            rt.submit(C.SetParams(values={"restitution": 2.0}))
        with pytest.raises(RuntimeCommandError, match="preset"):
            rt.submit(C.Launch(preset="imaginary"))
        with pytest.raises(RuntimeCommandError, match="not a runtime command"):
            rt.submit("start")


def test_params_apply_to_the_running_pipeline(reach):
    with make_runtime(reach) as rt:
        rt.submit(C.SetParams(values={"hit_height": 1.1, "gate_confidence": 0.99}))
        rt.run_for(0.05)
        assert rt.core.config.prediction.hit_height_m == 1.1
        assert rt.core.filter.config.gate_confidence == 0.99
        assert rt.snapshot().params["hit_height"] == 1.1
        rt.submit(C.ResetParams())
        rt.run_for(0.05)
        assert rt.snapshot().params["hit_height"] == pytest.approx(0.95)


@pytest.mark.parametrize("setup", ["idle", "running", "paused", "fault"])
def test_estop_works_from_every_state_and_latches(reach, setup):
    with make_runtime(reach) as rt:
        if setup != "idle":
            rt.submit(C.Start())
            rt.run_for(0.1)
        if setup == "paused":
            rt.submit(C.Pause())
            rt.run_for(0.05)
        if setup == "fault":
            rt.faults.set("loop_exception", loop="command")
            rt.run_for(0.05)
            assert rt.snapshot().state == SessionState.FAULT
        rt.submit(C.EStop(reason="test"))  # applied at once without a background thread
        assert rt.snapshot().state == SessionState.ESTOPPED
        with pytest.raises(RuntimeCommandError, match="latched"):
            rt.submit(C.Start())
        rt.submit(C.ClearEStop())
        rt.run_for(0.02)
        assert rt.snapshot().state == SessionState.STOPPED
        rt.submit(C.Start())
        rt.run_for(0.1)
        assert rt.snapshot().state == SessionState.RUNNING


def test_safe_stop_commands_zero_velocity_and_ready_posture(reach):
    with make_runtime(reach) as rt:
        rt.submit(C.Start())
        rt.run_for(0.2)
        rt.submit(C.Stop())
        rt.run_for(0.2)
        held = rt.backend.executor.active
        assert held.mode == 0 and np.allclose(held.movement[:2] * max(held.speed, 0.0), 0.0)
        assert held.vr_position is not None  # the ready posture's VR points
        published = rt.metrics().counters["published"]
        rt.run_for(0.2)
        assert rt.metrics().counters["published"] == published  # stopped: nothing more is streamed


def test_background_scheduler_with_a_slow_snapshot_reader(reach):
    rt = make_runtime(reach, perception="truth")
    try:
        rt.submit(C.Start())
        seen, stop = [], threading.Event()

        def slow_reader():
            while not stop.is_set():
                snap = rt.snapshot()
                time.sleep(0.05)  # a slow console panel holding a snapshot
                seen.append((snap.seq, snap.state))

        def fresh_seen() -> int:
            return len({seq for seq, _ in list(seen)})

        reader = threading.Thread(target=slow_reader)
        reader.start()
        rt.start_background()  # not paced: as fast as possible
        # Neither side starves the other: the scheduler advances simulated time while the reader holds
        # snapshots, and the reader keeps getting fresh ones. Waited for (bounded), never timed: on a
        # loaded machine both only take longer.
        deadline = time.monotonic() + 60.0
        while not (rt.snapshot().t_s > 0.3 and fresh_seen() > 3) and time.monotonic() < deadline:
            time.sleep(0.02)
        stop.set()
        reader.join()
        rt.stop_background()
        s = rt.snapshot()
        assert s.t_s > 0.3 and s.state == SessionState.RUNNING and not s.errors
        assert fresh_seen() > 3  # readers keep getting fresh snapshots
        assert s.metrics.rates_hz["command"] == pytest.approx(100.0, rel=0.02)  # sim-time rate unaffected
    finally:
        rt.close()


# ----------------------------------------------------------------------------- the perception front end under the core
from pipeline.config import PipelineConfig  # noqa: E402
from pipeline.core import PipelineCore  # noqa: E402
from pipeline.perception.frontend import PerceptionFrontend  # noqa: E402
from tests.fake_frames import BoxDetector, FrameBackend  # noqa: E402


def _frames_runtime(reach, *, confidence=0.55, present=lambda k: True, with_pose=True):
    backend = FrameBackend(with_pose=with_pose)
    config = PipelineConfig()
    frontend = PerceptionFrontend(config.perception, detector=BoxDetector(backend.ball_box, confidence, present))
    return Runtime(backend, config, core=PipelineCore(config, reach, frontend=frontend)), frontend


def _measured(rt) -> int:
    """Frames whose 3D measurement reached the ball filter (any filter verdict)."""
    return sum(v for k, v in rt.metrics().counters.items() if k.startswith("ekf_"))


def test_frames_are_measured_by_the_cores_front_end_where_the_ball_is(reach):
    rt, _ = _frames_runtime(reach)
    with rt:
        rt.submit(C.Start())
        rt.run_for(0.5)
        assert _measured(rt) >= 25  # 60 Hz frames, each with the ball
        est = rt.core.filter.predict_to(rt.backend.now_s())
        np.testing.assert_allclose(est.x[:3], rt.backend.p_world_ball(), atol=0.05)


@pytest.mark.parametrize(
    "values, stage",
    [({"acquisition_confidence": 0.6}, "task filter: no track starts from a 0.55 detection"),
     ({"detector_confidence": 0.6}, "task filter: tracked crops at 0.55 are rejected"),
     ({"hue_min": 80.0}, "task filter: the 71 deg ball is outside the hue range"),
     ({"value_min": 0.99}, "task filter: the ball is darker than the value floor")],
)  # fmt: skip
def test_a_perception_slider_changes_what_its_stage_does(reach, values, stage):
    baseline, _ = _frames_runtime(reach)
    tuned, frontend = _frames_runtime(reach)
    with baseline, tuned:
        tuned.submit(C.SetParams(values=values))  # after the front end exists: it must reach it live
        for rt in (baseline, tuned):
            rt.submit(C.Start())
            rt.run_for(0.5)
        assert _measured(baseline) >= 25
        assert _measured(tuned) <= 0.35 * _measured(baseline), stage
        assert frontend.task_filter.config is tuned.config.perception.task_filter


def test_the_tracker_extrapolation_slider_reaches_the_tracker(reach):
    """One detection in four is missing: bridged by extrapolation the track keeps its id; with 0 frames it restarts."""
    def track_ids(values):
        rt, frontend = _frames_runtime(reach, present=lambda k: k % 4 != 3)
        with rt:
            rt.submit(C.SetParams(values=values))
            rt.submit(C.Start())
            ids = set()
            for _ in range(40):
                rt.run_for(1 / 60)
                if frontend.tracker.track_id is not None:
                    ids.add(frontend.tracker.track_id)
        return ids

    assert len(track_ids({"tracker_extrapolation_frames": 5})) == 1
    assert len(track_ids({"tracker_extrapolation_frames": 0})) >= 5


def test_frames_without_a_camera_pose_are_dropped_and_counted(reach):
    rt, frontend = _frames_runtime(reach, with_pose=False)
    with rt:
        rt.submit(C.Start())
        rt.run_for(0.5)
        c = rt.metrics().counters
        assert c["frames_dropped_no_camera_pose"] == c["frames"] >= 25
        assert frontend.detector.calls == 0  # no pose was invented for the front end
        assert _measured(rt) == 0 and rt.snapshot().state == SessionState.RUNNING
