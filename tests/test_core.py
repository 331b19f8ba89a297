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


def test_perceive_frame_measures_the_ball_where_the_frame_puts_it_and_refuses_a_missing_pose(core):
    from pipeline.core import CoreInputError
    from pipeline.perception.frontend import PerceptionFrontend
    from tests.fake_frames import T_WORLD_CAMERA, BoxDetector, FrameBackend, ball_frame

    scene = FrameBackend(z_m=4.0)
    frontend = PerceptionFrontend(core.config.perception, detector=BoxDetector(scene.ball_box, 0.9))
    framed = PipelineCore(core.config, core.reach, frontend=frontend)
    steps = [framed.perceive_frame(0.02 * k, ball_frame(k, 0.02 * k, scene.intrinsics, scene.u, scene.v, 4.0), T_WORLD_CAMERA)
             for k in range(6)]  # fmt: skip
    assert all(s.measurement is not None for s in steps) and steps[-1].filter_step is not None
    for s in steps:
        np.testing.assert_allclose(s.measurement[0], scene.p_world_ball(), atol=0.05)
    assert framed.filter.initialised
    with pytest.raises(CoreInputError, match="T_world_camera"):
        framed.perceive_frame(0.2, ball_frame(6, 0.2, scene.intrinsics, scene.u, scene.v, 4.0), None)
    bad_pose = T_WORLD_CAMERA.copy()
    bad_pose[0, 3] = np.nan
    with pytest.raises(CoreInputError, match="finite"):
        framed.perceive_frame(0.2, ball_frame(6, 0.2, scene.intrinsics, scene.u, scene.v, 4.0), bad_pose)
    assert frontend.detector.calls == 6  # a refused frame never reached the front end


def test_set_config_reaches_every_perception_stage(core):
    import dataclasses

    from pipeline.perception.frontend import PerceptionFrontend
    from tests.fake_frames import BoxDetector, FrameBackend

    scene = FrameBackend()
    frontend = PerceptionFrontend(core.config.perception, detector=BoxDetector(scene.ball_box, 0.9))
    framed = PipelineCore(core.config, core.reach, frontend=frontend)
    p = core.config.perception
    tuned = dataclasses.replace(core.config, perception=dataclasses.replace(
        p, task_filter=dataclasses.replace(p.task_filter, min_confidence=0.7, hue_range_deg=(50.0, 90.0)),
        tracker=dataclasses.replace(p.tracker, max_missed_frames=2)))  # fmt: skip
    framed.set_config(tuned)
    assert frontend.config is tuned.perception
    assert frontend.task_filter.config.min_confidence == 0.7 and frontend.task_filter.config.hue_range_deg == (50.0, 90.0)
    assert frontend.tracker.config.max_missed_frames == 2
