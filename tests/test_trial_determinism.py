"""A trial must not depend on what the same process ran before it: a reset executor behaves as a fresh one.

The sequential and parallel evaluations reuse one SonicExecutor for many trials (sim.parallel); if any of its state
(the gait's pendulum and CoM filters, IK warm starts, the fall monitor, the arm hold) survived ``reset``, a trial's
outcome would depend on its worker and on the trials before it.
"""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.sonic.protocol import PlannerMessage


def _messages():
    """A short, fixed command sequence: walk forward-left while the right arm reaches out, then a turn in place."""
    walk = PlannerMessage(mode=2, movement=np.array([1.0, 0.6, 0.0]), facing=np.array([1.0, 0.0, 0.0]), speed=1.2,
                          vr_position=np.array([0.25, 0.25, 0.05, 0.35, -0.35, 0.15, 0.0, 0.0, 0.45]),
                          vr_orientation=np.tile([1.0, 0.0, 0.0, 0.0], 3))  # fmt: skip
    swing = PlannerMessage(mode=2, movement=np.array([0.0, -1.0, 0.0]), facing=np.array([0.8, -0.6, 0.0]), speed=0.8,
                           vr_position=np.array([0.25, 0.25, 0.05, 0.45, -0.15, 0.35, 0.0, 0.0, 0.45]),
                           vr_orientation=np.tile([1.0, 0.0, 0.0, 0.0], 3))  # fmt: skip
    return walk, swing


def _drive(world, ex, resets: tuple[int, int], duration_s: float = 1.2) -> np.ndarray:
    """World and executor reset as run_trial does (with the per-trial reset counts sim.parallel sets), then the fixed
    commands at 50 Hz; the rows are the 29 joints and the pelvis position at every 20 ms."""
    ex.base.resets, ex.sensors.resets = resets
    world.reset()
    ex.reset()
    walk, swing = _messages()
    rows = []
    while world.t_s < duration_s - 1e-9:
        ex.receive_message(walk if world.t_s < 0.6 else swing, world.t_s)
        world.step(10, pre_step=ex.pre_step)
        rows.append(np.concatenate([world.joint_q(), world.base_pose()[:3, 3]]))
    return np.array(rows)


@pytest.fixture(scope="module")
def runs():
    from sim.sonic_executor import SonicExecutor
    from sim.world import SimWorld

    world = SimWorld()
    ex = SonicExecutor(world)
    resets = (ex.base.resets, ex.sensors.resets)
    first = _drive(world, ex, resets)
    again = _drive(world, ex, resets)  # the same object, reset in between
    world2 = SimWorld()
    fresh = _drive(world2, SonicExecutor(world2), resets)
    return first, again, fresh


def test_the_commands_really_move_the_legs_and_arms(runs):
    first, _, _ = runs
    assert np.linalg.norm(first[-1, 29:31] - first[0, 29:31]) > 0.1  # the pelvis walked
    assert np.ptp(first[:, :12], axis=0).max() > 0.1  # the legs stepped
    assert np.ptp(first[:, 15:], axis=0).max() > 0.2  # the arms moved


def test_a_reset_executor_repeats_its_first_run_exactly(runs):
    first, again, _ = runs
    np.testing.assert_array_equal(again, first)


def test_a_reset_executor_runs_as_a_fresh_one(runs):
    first, _, fresh = runs
    np.testing.assert_array_equal(fresh, first)
