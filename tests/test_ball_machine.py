"""Ball machine: seeded presets that land where they aim, inside the bands they promise."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pipeline.court import Court
from sim.ball import fly_ball
from sim.ball_machine import PRESETS, SPIN_RPS_RANGE, BallMachine, BallMachineError, explicit_launch, first_bounce
from sim.court_surface import COURT_PROFILES

COURT = Court()


def _y_at_x0(launch) -> float:
    # Plan-view path is a straight line: interpolate where it crosses the robot's start line.
    p, v = launch.p_world, launch.v_world
    return float(p[1] + (0.0 - p[0]) * v[1] / v[0])


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_preset_launches_bounce_in_robot_half_within_band(preset):
    machine = BallMachine(preset, seed=3)
    pr = PRESETS[preset]
    for _ in range(8):
        launch = machine.sample()
        assert pr.speed_mps[0] <= launch.speed_mps <= pr.speed_mps[1]
        assert pr.x_m[0] <= launch.p_world[0] <= pr.x_m[1]
        # Flown by the simulator's RK4 with its drag, Magnus lift and spin decay, the ball lands on target.
        traj = fly_ball(launch.p_world, launch.v_world, launch.omega_world_radps, 2.5, surface=launch.surface, dt_s=2e-3)
        assert traj.bounces, "the launch must reach the court"
        p_b = traj.bounces[0][1]
        assert COURT.in_robot_half(p_b[0], p_b[1])
        np.testing.assert_allclose(p_b[:2], launch.p_bounce_target[:2], atol=0.03)
        # Net clearance along the same flight: the ball centre passes x = net above the tape by the margin.
        k = int(np.argmax(traj.p_world[:, 0] <= COURT.net_x_m))
        assert k > 0
        z_net = traj.p_world[k, 2] - 0.0335  # ball bottom
        assert z_net - COURT.net_height_at(traj.p_world[k, 1]) >= pr.net_clearance_m - 0.03
        assert abs(_y_at_x0(launch)) <= pr.lateral_band_m + 1e-9


def test_standard_preset_matches_brief():
    launch = BallMachine("standard", seed=0).sample()
    assert 23.0 <= launch.p_world[0] <= 24.0 and 0.8 <= launch.p_world[2] <= 1.2
    assert launch.v_world[0] < 0  # towards the robot


def test_same_seed_same_stream_other_seed_differs():
    a = [BallMachine("standard", seed=7).sample() for _ in range(1)][0]
    b = BallMachine("standard", seed=7).sample()
    c = BallMachine("standard", seed=8).sample()
    np.testing.assert_array_equal(a.v_world, b.v_world)
    assert not np.allclose(a.v_world, c.v_world)


def test_presets_order_by_difficulty():
    def mean_speed(name):
        m = BallMachine(name, seed=1)
        return np.mean([m.sample().speed_mps for _ in range(6)])

    assert mean_speed("easy") < mean_speed("standard") < mean_speed("hard")


def test_unknown_preset_lists_choices():
    with pytest.raises(BallMachineError, match="standard"):
        BallMachine("brutal")


def test_explicit_launch_validates():
    launch = explicit_launch(np.array([20.0, 0, 1]), np.array([-15.0, 0, 2]))
    assert launch.preset == "explicit"
    with pytest.raises(BallMachineError):
        explicit_launch(np.array([np.nan, 0, 1]), np.zeros(3))


def test_standard_mix_draws_every_spin_class_at_20_to_60_revs_about_the_horizontal_axis():
    machine = BallMachine("standard", seed=2)
    launches = [machine.sample() for _ in range(30)]
    classes = {launch.spin_class for launch in launches}
    assert classes == {"flat", "topspin", "slice"}
    for launch in launches:
        w, v = launch.omega_world_radps, launch.v_world
        rate = np.linalg.norm(w) / (2 * np.pi)
        if launch.spin_class == "flat":
            assert rate == 0.0
            continue
        assert SPIN_RPS_RANGE[0] <= rate <= SPIN_RPS_RANGE[1]
        assert abs(w[2]) < 1e-9 and abs(np.dot(w[:2], v[:2])) < 1e-6  # horizontal, across the flight
        topspin = np.dot(w, np.cross([0.0, 0.0, 1.0], v)) > 0  # the ball's top turns forwards
        assert topspin == (launch.spin_class == "topspin") == (launch.spin_rps > 0)


def test_spin_mode_and_court_change_spin_and_surface_but_not_the_machine_geometry():
    flat = BallMachine("standard", seed=5, spin="flat")
    mixed = BallMachine("standard", seed=5, spin="mixed", court_surface="clay")
    top = BallMachine("standard", seed=5, spin="topspin")
    same = 0
    for _ in range(9):
        a, b, c = flat.sample(), mixed.sample(), top.sample()
        # Same (seed, index): same machine position, speed and target, unless the spin made that draw
        # infeasible (it cannot reach the target, or skims the net) and the launch redrew.
        same += bool(np.array_equal(a.p_world, b.p_world) and np.array_equal(a.p_bounce_target, b.p_bounce_target))
        assert a.spin_class == "flat" and c.spin_class == "topspin"
        assert a.court == "hard" and b.court == "clay"
        lo, hi = COURT_PROFILES["clay"].sliding_friction
        assert lo <= b.surface.sliding_friction <= hi
    assert same >= 6
    with pytest.raises(BallMachineError, match="mixed"):
        BallMachine("standard", spin="knuckle")
    with pytest.raises(BallMachineError, match="grass"):
        BallMachine("standard", court_surface="carpet")


def test_spin_and_surface_draws_depend_on_seed_and_index_only():
    a = BallMachine("hard", seed=11)
    b = BallMachine("hard", seed=11)
    la = [a.sample() for _ in range(4)]
    lb = [b.sample() for _ in range(4)]
    for x, y in zip(la, lb):
        assert (x.spin_class, x.spin_rps, x.surface) == (y.spin_class, y.spin_rps, y.surface)
    other = [BallMachine("hard", seed=12).sample() for _ in range(1)][0]
    assert other.surface != la[0].surface


def test_launch_record_carries_spin_court_and_drawn_surface():
    d = BallMachine("standard", seed=0).sample().to_dict()
    assert {"omega_world_radps", "spin_class", "spin_rps", "court", "surface"} <= set(d)
    assert set(d["surface"]) >= {"restitution", "sliding_friction"}
    explicit = explicit_launch(np.array([20.0, 0, 1]), np.array([-15.0, 0, 2]), omega_world_radps=np.array([0, -100.0, 0]),
                               court="grass")  # fmt: skip
    assert explicit.spin_class == "custom" and explicit.court == "grass"
    with pytest.raises(BallMachineError, match="court"):
        explicit_launch(np.array([20.0, 0, 1]), np.array([-15.0, 0, 2]), court="ice")


def test_evaluation_summary_reports_hit_and_return_per_spin_class_and_court():
    from sim.evaluation import EvalConfig, EvaluationError, TrialResult, summarize
    from sim.referee import Verdict

    def trial(i, spin_class, court, hit, returned):
        launch = explicit_launch(np.array([20.0, 0, 1]), np.array([-15.0, 0, 2]), index=i, court=court)
        launch = dataclasses.replace(launch, spin_class=spin_class)
        verdict = Verdict(hit=hit, returned=returned, reason=None if returned else "no_contact", t_hit_s=None,
                          p_landing_world=None)  # fmt: skip
        return TrialResult(index=i, launch=launch, verdict=verdict, sim_time_s=1.0, wall_time_s=1.0, measurements=10,
                           lateral_offset_m=0.0)  # fmt: skip

    results = [trial(0, "topspin", "hard", True, True), trial(1, "topspin", "clay", True, False),
               trial(2, "slice", "clay", False, False), trial(3, "flat", "hard", True, True)]  # fmt: skip
    s = summarize(results)
    assert s["by_spin_class"]["topspin"] == {"trials": 2, "hits": 2, "returns": 1, "hit_rate": 1.0, "return_rate": 0.5}
    assert s["by_spin_class"]["slice"]["hit_rate"] == 0.0 and s["by_spin_class"]["flat"]["return_rate"] == 1.0
    assert s["by_court"]["clay"] == {"trials": 2, "hits": 1, "returns": 0, "hit_rate": 0.5, "return_rate": 0.0}
    row = results[1].to_dict()
    assert row["spin_class"] == "topspin" and row["court"] == "clay" and row["launch"]["surface"] is not None
    with pytest.raises(EvaluationError, match="spin"):
        EvalConfig(spin="knuckle")
    with pytest.raises(EvaluationError, match="court"):
        EvalConfig(court="ice")
