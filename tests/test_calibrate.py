"""`cyboracket calibrate-executor`: a recording made against the sonic executor with known parameters is recovered."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cyboracket_console.cli import main
from cyboracket_console.commands.calibrate_executor import record_g1_debug, record_planner, record_pose_estimate
from cyboracket_console.runtime.recording import SessionRecorder
from pipeline.frames import make_transform, rot_z
from pipeline.sonic.protocol import PlannerMessage, encode_planner
from sim.executor_calibration import tracking_lag_s
from sim.executor_params import load_params, make_executor
from sim.sonic_base import SonicBaseConfig
from sim.sonic_executor import SonicExecutor, SonicExecutorConfig

TRUE_BASE = SonicBaseConfig(position_halflife_s=0.6, pickup_jitter_s=0.03, walk_band_mps=(0.8, 1.3), max_speed_mps=1.8,
                            max_accel_forward_mps2=2.0, max_accel_backward_mps2=1.2, max_accel_lateral_mps2=1.1, seed=4)  # fmt: skip
# (start [s], mode, direction, speed): forward run to the cap, sideways and backwards walks, a walk above its band.
SCHEDULE = [(0.0, 0, (0.0, 0.0), 0.0), (0.4, 3, (1.0, 0.0), 3.0), (2.9, 2, (0.0, 1.0), 1.2), (4.9, 2, (1.0, 0.0), 1.6),
            (7.4, 2, (-1.0, 0.0), 1.0), (9.6, 1, (0.6, -0.8), 0.5), (11.0, 0, (0.0, 0.0), 0.0)]  # fmt: skip
DURATION_S = 12.0


def _message(t: float) -> PlannerMessage:
    start, mode, d, speed = [s for s in SCHEDULE if s[0] <= t + 1e-9][-1]
    # The right wrist sweeps in the pelvis frame (1.2 Hz, +/-12 cm) so the arm's tracking lag shows.
    wrist = np.array([0.3 + 0.12 * math.sin(2 * math.pi * 1.2 * t), -0.25, 0.1 + 0.08 * math.cos(2 * math.pi * 1.2 * t)])
    pos = np.concatenate([[0.25, 0.2, 0.1], wrist, [0.05, 0.0, 0.45]])
    return PlannerMessage(mode=mode, movement=np.array([*d, 0.0]), facing=np.array([1.0, 0.0, 0.0]), speed=speed,
                          vr_position=pos, vr_orientation=np.tile([1.0, 0.0, 0.0, 0.0], 3))  # fmt: skip


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A 12 s session against the sonic executor with TRUE_BASE: commands at 100 Hz, g1_debug at 50 Hz."""
    from sim.world import SimWorld

    world = SimWorld()
    ex = SonicExecutor(world, SonicExecutorConfig(base=TRUE_BASE))
    ex.reset()
    path = tmp_path_factory.mktemp("calib") / "session.mcap"
    rec = SessionRecorder(path)
    t_fine, q_fine, qt_fine = [], [], []
    k = 0
    while world.t_s < DURATION_S - 1e-9:
        t = world.t_s
        msg = _message(t)
        ex.receive(encode_planner(msg), t)
        record_planner(rec, t, msg)
        world.step(10, pre_step=ex.pre_step)
        if k % 2 == 0:
            state = ex.g1_debug_state()
            assert "base_pos_world" not in state  # g1_debug carries no position, as on the robot
            record_g1_debug(rec, world.t_s, state)
            # The envelope is fitted from the pose estimate the runtime records (/robot/state). The stepping
            # pelvis sways and bobs around SONIC's root at the step frequency (accelerations as large as the
            # envelope's), which the envelope fit does not filter out yet; the recording stands in the root the
            # G1's envelope acts on (the executor's realised base) for a stride-filtered, perfect estimate. The
            # estimator's own accuracy is tested in tests/test_odometry.py and tests/test_robot_state.py.
            T_root = make_transform(rot_z(ex.base.yaw_rad), np.array([*ex.base.p_xy, ex.base.height_m]))
            record_pose_estimate(rec, world.t_s, T_root)
        t_fine.append(world.t_s)
        q_fine.append(world.joint_q()[12:])
        qt_fine.append(ex.q_target[12:].copy())
        k += 1
    rec.close()
    lag_100hz = tracking_lag_s(np.array(t_fine), np.array(qt_fine), np.array(q_fine))
    return path, lag_100hz


def test_calibration_recovers_the_parameters_of_the_recording(recording, tmp_path, capsys):
    path, lag_direct = recording
    out = tmp_path / "params.json"
    assert main(["calibrate-executor", str(path), "--out", str(out), "--max-iterations", "120"]) == 0
    base, data = load_params(out)
    # The replay uses a fixed pick-up delay where the recording had a random one: a small bias remains.
    assert base.position_halflife_s == pytest.approx(TRUE_BASE.position_halflife_s, rel=0.12)
    # The mean pick-up delay (half the uniform jitter's width) within 15 ms.
    assert 0.5 * base.pickup_jitter_s == pytest.approx(0.5 * TRUE_BASE.pickup_jitter_s, abs=0.015)
    assert base.walk_band_mps[1] == pytest.approx(1.3, abs=0.05)
    assert base.run_band_mps == SonicBaseConfig().run_band_mps  # the 3 m/s run never hit its 3.0 top: prior kept
    assert base.max_speed_mps == pytest.approx(1.8, rel=0.03)
    assert base.max_accel_forward_mps2 == pytest.approx(2.0, rel=0.1)
    assert base.max_accel_backward_mps2 == pytest.approx(1.2, rel=0.1)
    assert base.max_accel_lateral_mps2 == pytest.approx(1.1, rel=0.1)
    assert "walk_band_mps" in data["identified"] and "run_band_mps" not in data["identified"]
    # The arm lag from 50 Hz g1_debug agrees with the one measured at 100 Hz in the simulation (a few ms: the
    # feed-forward makes the joints follow their 50 Hz targets closely in time; the error is in amplitude).
    assert lag_direct is not None and data["arm_tracking_lag_s"] is not None
    assert data["arm_tracking_lag_s"] == pytest.approx(lag_direct, abs=0.012)
    # The executor loads the file.
    from sim.world import SimWorld

    ex = make_executor("sonic", SimWorld(), out)
    assert ex.base.config.walk_band_mps == base.walk_band_mps
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["out"] == str(out)


def test_tracking_lag_of_a_delayed_signal():
    t = np.arange(0.0, 4.0, 0.01)
    target = np.stack([np.sin(2 * np.pi * 1.3 * t), 0.5 * np.cos(2 * np.pi * 0.7 * t)], axis=1)
    delayed = np.stack([np.sin(2 * np.pi * 1.3 * (t - 0.043)), 0.5 * np.cos(2 * np.pi * 0.7 * (t - 0.043))], axis=1)
    assert tracking_lag_s(t, target, delayed) == pytest.approx(0.043, abs=0.003)
    assert tracking_lag_s(t, np.zeros((len(t), 2)), delayed) is None  # no target motion: no lag


def test_bad_recording_is_a_clear_error(tmp_path, capsys):
    path = tmp_path / "empty.mcap"
    SessionRecorder(path).close()
    assert main(["calibrate-executor", str(path), "--out", str(tmp_path / "p.json")]) == 2
    assert "cannot calibrate" in capsys.readouterr().err
