from __future__ import annotations

import numpy as np
import pytest

from pipeline.core import PipelineCore
from pipeline.kinematics.g1 import G1Kinematics
from sim.g1_model import resolve_g1_mjcf


@pytest.fixture(scope="module")
def core():
    return PipelineCore.for_kinematics(G1Kinematics.from_mjcf(resolve_g1_mjcf().path))


def test_an_uncertain_far_track_moves_the_base_sideways_before_it_can_be_planned_on(core):
    core.reset()
    # A ball 18 m out flying towards the robot's right, seen with a D455-like depth error of ~0.6 m.
    p0, v0 = np.array([18.0, -0.6, 1.6]), np.array([-17.0, -0.6, 1.0])
    R = np.diag([0.6**2, 0.03**2, 0.03**2])
    for k in range(12):
        t = 0.01 * k
        p = p0 + v0 * t + np.array([0.0, 0.0, -4.9 * t * t])
        core.perceive(t, p, R)
    cycle = core.plan(0.11, np.eye(4))
    assert not cycle.export.ok  # still too uncertain to plan a contact on
    assert not cycle.plan.valid and cycle.plan.pursuit_base_xy is not None
    assert cycle.plan.pursuit_base_xy[0] == pytest.approx(0.0)  # range is noisy: x left alone
    # but it steps to the ball's side (-y), less the racket's 0.7 m reach to the right of the pelvis
    assert -1.2 < cycle.plan.pursuit_base_xy[1] < -0.2
