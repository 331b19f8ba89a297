"""Ball machine: seeded presets that land where they aim, inside the bands they promise."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.court import Court
from pipeline.estimation.dynamics import BallModel
from sim.ball_machine import PRESETS, BallMachine, BallMachineError, explicit_launch, first_bounce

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
        p_b, clearance = first_bounce(launch.p_world, launch.v_world, BallModel(), COURT)
        assert p_b is not None and COURT.in_robot_half(p_b[0], p_b[1])
        assert clearance >= pr.net_clearance_m - 1e-6
        np.testing.assert_allclose(p_b[:2], launch.p_bounce_target[:2], atol=0.02)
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
