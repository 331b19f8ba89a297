"""Counterfactual replay: the operator's request, what a recording says, plan replay and paired resimulation."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

from cyboracket_console.params import ParamError
from cyboracket_console.runtime.recording import SessionRecorder, load_session
from cyboracket_console.whatif import (
    SimSetup, WhatIfError, params_at, parse_settings, recorded_balls, resimulate, session_setup,
)  # fmt: skip
from cyboracket_console.whatif_plans import replay_plans


def test_settings_use_the_registry_names_and_refuse_bad_items():
    assert parse_settings(["hit_height=1.1", "reaction_window_max=1.2,swing_lead=0.3"]) == {
        "hit_height": 1.1, "reaction_window_max": 1.2, "swing_lead": 0.3}
    with pytest.raises(ParamError, match="hit_height"):  # an unknown name: the message lists the valid ones
        parse_settings(["hit_heigth=1.1"])
    with pytest.raises(ParamError):  # outside the slider's range
        parse_settings(["hit_height=7"])
    with pytest.raises(WhatIfError, match="NAME=VALUE"):
        parse_settings(["hit_height"])


def test_parameters_at_a_time_follow_the_recorded_changes(tmp_path):
    path = tmp_path / "s.mcap"
    rec = SessionRecorder(path)
    rec.write("/params", 1.0, {"values": {"hit_height": 1.0}, "source": "api"})
    rec.write("/params", 5.0, {"values": {"hit_height": 1.2, "swing_lead": 0.3}, "source": "console"})
    rec.close()
    r = load_session(path)
    start = {"hit_height": 0.9}
    assert params_at(r, 0.5, start)["hit_height"] == 0.9
    assert params_at(r, 2.0, start)["hit_height"] == 1.0
    late = params_at(r, 6.0, start)
    assert late["hit_height"] == 1.2 and late["swing_lead"] == 0.3


def test_a_real_robot_session_is_split_into_balls_by_measurement_gaps(tmp_path):
    path = tmp_path / "g1.mcap"
    rec = SessionRecorder(path)
    for t in [0.0, 0.02, 0.04, 0.06] + [3.0, 3.02, 3.04]:  # two balls, 2.9 s apart, no launches (no ball machine)
        rec.write("/perception/detection", t, {"frame_id": 0, "p_world": [5.0, 0.0, 1.0], "R_world": list(np.eye(3).ravel()),
                                               "status": "accepted", "frame_t_s": t})  # fmt: skip
    rec.close()
    balls = recorded_balls(load_session(path))
    assert len(balls) == 2
    assert balls[0].t_start_s < 0.0 < 0.06 < balls[0].t_end_s <= balls[1].t_start_s < 3.0
    assert all(b.launch is None for b in balls)
    with pytest.raises(WhatIfError, match="no recorded launches"):
        resimulate(load_session(path), {})


@pytest.fixture(scope="module")
def sim_session(tmp_path_factory):
    """One recorded launch (the standard preset's middle ball) on the simulation, lockstep, with its setup."""
    from cyboracket_console.runtime import commands as C
    from cyboracket_console.runtime.backends import SimBackend, SimBackendConfig
    from cyboracket_console.runtime.loops import Runtime
    from cyboracket_console.viser_app.panels import default_manual_launch
    from cyboracket_console.whatif import record_session_setup
    from pipeline.config import PipelineConfig

    path = tmp_path_factory.mktemp("whatif") / "sim.mcap"
    config = PipelineConfig()
    backend = SimBackend(SimBackendConfig(perception="noisy", seed=3, executor="ideal"), config)
    speed, el, az, origin = default_manual_launch("standard")
    with Runtime(backend, config, realtime=False, record_path=path) as rt:
        record_session_setup(rt, SimSetup(seed=3, perception="noisy", executor="ideal"))
        rt.submit(C.Start())
        rt.submit(C.Launch(speed_mps=speed, elevation_deg=el, azimuth_deg=az, origin_world=origin))
        rt.run_until(lambda r: r.snapshot().stats.trials >= 1, 12.0)
        assert rt.snapshot().stats.trials == 1
    return load_session(path)


def test_the_recording_says_how_the_simulation_ran(sim_session):
    params, setup = session_setup(sim_session)
    assert setup == SimSetup(seed=3, perception="noisy", executor="ideal", known=True)
    assert params["hit_height"] == pytest.approx(0.95)
    balls = recorded_balls(sim_session)
    assert len(balls) == 1 and balls[0].launch is not None and balls[0].outcome is not None


def test_replay_with_the_session_parameters_sends_the_same_plan(sim_session):
    """The pipeline is pure: the recorded inputs in the recorded order give the plan that was sent."""
    report = replay_plans(sim_session, {})
    (ball,) = report.balls
    assert ball["sent"]["valid"], "the standard middle ball is planned"
    assert ball["replayed"]["t_hit_s"] == pytest.approx(ball["sent"]["t_hit_s"], abs=1e-6)
    assert ball["replay_error"]["dp_hit_m"] < 1e-6 and ball["replay_error"]["dbase_m"] < 1e-6


NARROW_GATE = {"export_max_sigma": 0.01, "reaction_window_min": 1.0}


def test_replay_with_a_narrow_export_gate_loses_the_plan(sim_session):
    """A 1 cm position-sigma export gate with plans accepted only 1 s or more before contact: the ball is then
    still over 10 m out, where one D455 depth reading is off by decimetres (the depth error grows as z^2), so
    the estimate is never that sure in time: no plan. (Near the robot the sigma does fall below 1 cm.)"""
    report = replay_plans(sim_session, NARROW_GATE)
    (ball,) = report.balls
    assert ball["sent"]["valid"] and not ball["changed"]["valid"]
    assert ball["diff"]["validity"] == "lost the plan"
    assert ball["changed"]["reason"]


def test_resimulation_pairs_each_ball_on_the_same_noise(sim_session):
    """Unchanged parameters: both re-runs of a ball see the same launch and the same noise, so the same outcome."""
    report = resimulate(sim_session, {"hit_height": 0.95})
    (ball,) = report.balls
    assert ball["baseline"] == ball["changed"]
    assert report.summary["hit_difference"] == 0 and report.summary["outcome_changed"] == 0
    assert report.setup["seed"] == 3 and report.notes == []


def test_cli_prints_a_per_ball_table_and_json(sim_session, capsys):
    from cyboracket_console.cli import main

    assert main(["replay", str(sim_session.path), "--set", "export_max_sigma=0.01,reaction_window_min=1.0"]) == 0
    out = capsys.readouterr().out
    assert "lost the plan" in out and "1 sent -> 0 with the changes" in out
    assert main(["replay", str(sim_session.path), "--set", "hit_height=0.95", "--json"]) == 0
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert data["mode"] == "replay" and len(data["balls"]) == 1
    assert main(["replay", str(sim_session.path), "--set", "nope=1"]) == 2
    assert "nope" in capsys.readouterr().out


def write_ballistic_session(path, *, duration_s: float = 1.6) -> None:
    """A small recording a what-if can replay: one launch, 60 Hz measurements of a dragged ballistic ball
    (the estimator's own flight model, no bounce before the robot), a standing robot, plan and command cycles."""
    from pipeline.estimation.dynamics import BallModel

    model = BallModel()
    rec = SessionRecorder(path)
    p, v = np.array([11.0, 0.4, 1.1]), np.array([-13.0, 0.0, 2.2])
    launch = {"p_world": list(p), "v_world": list(v), "preset": "explicit", "seed": -1, "index": 0, "p_bounce_target": None}
    rec.write("/session", 0.0, {"event": "launch", "state": "running", "detail": "trial 0"})
    T_pelvis = np.eye(4)
    T_pelvis[2, 3] = 0.79
    dt = 0.001
    t, next_meas, next_plan, next_cmd, next_robot = 0.0, 0.0, 0.0, 0.0, 0.0
    while t < duration_s:
        if t >= next_robot - 1e-9:
            rec.write("/robot/state", t, {"q_joints": [0.0] * 29, "T_world_pelvis": T_pelvis, "T_world_camera": np.eye(4)})
            next_robot += 0.02
        if t >= next_meas - 1e-9 and p[0] > 0.5:
            rec.write("/perception/detection", t, {"frame_id": int(t * 60), "p_world": p, "R_world": np.eye(3) * 0.02**2,
                                                   "status": "accepted", "frame_t_s": t})  # fmt: skip
            next_meas += 1.0 / 60.0
        if t >= next_plan - 1e-9:
            rec.write("/plan", t, {"current": None, "fallback": None})
            next_plan += 0.02
        if t >= next_cmd - 1e-9:
            rec.write("/sonic/planner", t, {"mode": 0})
            next_cmd += 0.01
        speed = np.linalg.norm(v)
        a = np.array([0.0, 0.0, -9.81]) - (model.k1_per_s + model.k2_per_m * speed) * v
        p, v, t = p + v * dt, v + a * dt, t + dt
    rec.write("/trials", duration_s, {"index": 0, "outcome": "late", "hit": False, "returned": False, "reason": "late",
                                      "launch": launch, "timed_out": False})  # fmt: skip
    rec.close()


def test_what_if_panel_runs_the_replay_in_a_child_process(tmp_path):
    """The panel's child process produces the per-ball comparison; the console's own threads never run it."""
    import time

    from cyboracket_console.params import DEFAULT_REGISTRY
    from cyboracket_console.viser_app.whatif_panel import WhatIfPanel
    from tests.test_viser_outcomes import _free_port

    import viser

    sessions = tmp_path / "sessions"
    sessions.mkdir()
    write_ballistic_session(sessions / "ball.mcap")
    server = viser.ViserServer(port=_free_port(), verbose=False)
    try:
        panel = WhatIfPanel(server.gui, sessions, DEFAULT_REGISTRY)
        panel.start("ball.mcap", "hit_heigth=1.0", False)
        assert panel.process is None and "hit_heigth" in panel.status.content  # refused before any process starts
        panel.start("ball.mcap", "hit_height=1.0", False)
        assert panel.process is not None and panel.process.pid != os.getpid()
        deadline = time.monotonic() + 240
        while panel.process is not None:
            assert time.monotonic() < deadline, f"what-if still running: {panel.status.content}"
            panel.update()
            time.sleep(0.2)
        assert panel.last_report is not None, panel.status.content
        assert panel.last_report["changes"] == {"hit_height": 1.0}
        (ball,) = panel.last_report["balls"]
        assert not ball["sent"]["valid"]  # nothing was sent for this ball: every difference is "gained a plan" or none
        assert "| 0 | late |" in panel.table.content
    finally:
        server.stop()
