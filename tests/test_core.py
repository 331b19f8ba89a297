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
    assert not cycle.plan.valid and cycle.plan.pursuit is not None
    p_base_xy = cycle.plan.pursuit.p_world_base_xy
    assert p_base_xy[0] == pytest.approx(0.0)  # range is noisy: x left alone
    # but it steps to the ball's side (-y), less the racket's 0.7 m reach to the right of the pelvis
    assert -1.2 < p_base_xy[1] < -0.2


def _ballistic_track(core, p0, v0, n=30, dt=0.01):
    """Feed the core a drag-free ballistic track (exact positions, small covariance) up to t = (n - 1) dt."""
    R = np.diag([0.01**2] * 3)
    for k in range(n):
        t = dt * k
        core.perceive(t, p0 + v0 * t + np.array([0.0, 0.0, -4.9 * t * t]), R)
    return dt * (n - 1)


def test_the_hit_height_z0_moves_the_plan_not_only_the_drawing(core):
    """prediction.hit_height_m (the "hit height z0" slider) is the one preferred hitting height: raised to
    1.15 m, the plan takes the contact on that plane of the height band, where it took 0.95 m before."""
    from pipeline.config import PipelineConfig, pipeline_config_for_executor, replace_path
    from pipeline.planning.executor_model import IDEAL_EXECUTOR

    heights = {}
    for z0 in (0.95, 1.15):
        # A base that gets anywhere in time (the ideal stand-in's model), so that only the height preference decides.
        config = replace_path(pipeline_config_for_executor(IDEAL_EXECUTOR), "prediction.hit_height_m", z0)
        core.set_config(config)
        core.reset()
        # A high ball that bounces near the robot and rises above 1.25 m: every height of the band is crossed
        # after the bounce with time to spare, so the height preference decides.
        t = _ballistic_track(core, np.array([10.0, -0.7, 2.0]), np.array([-10.0, 0.0, 3.5]))
        plan = core.plan(t, np.eye(4)).plan
        assert plan.valid, plan.reasons
        heights[z0] = float(plan.p_world_hit[2])
    core.set_config(PipelineConfig())
    assert heights[0.95] == pytest.approx(0.95) and heights[1.15] == pytest.approx(1.15)


def test_a_stale_camera_gives_a_no_plan_with_the_reason(core):
    from pipeline.planning.plan import NoPlan

    core.reset()
    t = _ballistic_track(core, np.array([9.0, -0.7, 1.6]), np.array([-7.0, 0.0, 2.0]))
    cycle = core.plan(t, np.eye(4), invalid_reason="camera stale")
    assert isinstance(cycle.plan, NoPlan) and cycle.plan.reasons == ("camera stale",)
    assert not hasattr(cycle.plan, "t_hit_s")  # no NaN-filled contact fields to misread


def test_the_swing_timing_has_one_field_that_shapes_the_stroke(core):
    """swing.forward_swing_s is the only copy: the target generator's backswing angle follows it
    (theta_b = V T / (2 r) grows with the forward-swing time T), there is no targets.swing to drift."""
    from pipeline.config import PipelineConfig, replace_path
    from pipeline.planning.stroke import SwingKeyframes

    config = PipelineConfig()
    assert not hasattr(config.targets, "swing") and not hasattr(config.targets, "limits")
    core.reset()
    t = _ballistic_track(core, np.array([9.0, -0.7, 1.6]), np.array([-7.0, 0.0, 2.0]))
    plan = core.plan(t, np.eye(4)).plan
    assert plan.valid
    T_pelvis_world = np.eye(4)
    short = replace_path(config, "swing.forward_swing_s", 0.1)
    k_default = SwingKeyframes(plan, T_pelvis_world, config.targets, config.swing)
    k_short = SwingKeyframes(plan, T_pelvis_world, short.targets, short.swing)
    if config.targets.backswing_range_rad[0] < k_default.theta_back < config.targets.backswing_range_rad[1]:
        assert k_short.theta_back == pytest.approx(k_default.theta_back * 0.1 / config.swing.forward_swing_s)
    else:
        assert k_short.theta_back <= k_default.theta_back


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
