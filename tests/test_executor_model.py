"""The executor model the planner reads: calibration reduction, base response, envelope, bands, pelvis height."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pipeline.config import PipelineConfig, pipeline_config_for_executor
from pipeline.frames import make_transform
from pipeline.planning.base_motion import BaseMotionLimits, predict_pursuit, pursuit_trajectory
from pipeline.planning.command import LocomotionMode
from pipeline.planning.executor_model import (
    IDEAL_EXECUTOR, SONIC_EXECUTOR, ExecutorModel, ExecutorModelError, executor_model_for, spring_equivalent_lag,
)  # fmt: skip
from pipeline.planning.navigation import nav_command
from pipeline.planning.targets_config import TargetConfig


def _sonic_spring_restarted(v_cmd: float, halflife_s: float, period_s: float, t_end_s: float, dt_s: float = 1e-3):
    """SONIC's root-spring velocity (v(t) = v_c + (v0 - v_c)(1 - y t) e^(-y t), y = 2 ln 2 / halflife), a new plan
    from the current velocity every period_s, sampled at the replan instants."""
    y = 2.0 * math.log(2.0) / halflife_s
    v, out = 0.0, []
    for _ in range(int(round(t_end_s / period_s))):
        v0 = v
        v = v_cmd + (v0 - v_cmd) * (1.0 - y * period_s) * math.exp(-y * period_s)
        out.append(v)
    return np.array(out)


def test_the_equivalent_lag_reproduces_the_restarted_spring_at_every_replan():
    tau = spring_equivalent_lag(0.8, 0.1)
    spring = _sonic_spring_restarted(1.0, 0.8, 0.1, 2.0)
    t = 0.1 * np.arange(1, len(spring) + 1)
    np.testing.assert_allclose(1.0 - np.exp(-t / tau), spring, atol=1e-9)
    # A stiffer spring (shorter halflife) is a shorter lag.
    assert spring_equivalent_lag(0.4, 0.1) < tau


def test_calibration_file_reduces_to_the_model(tmp_path):
    # Dead time: half a planner period, half the pick-up jitter, the fixed delay, the look-ahead.
    cal = {"base": {"planner_period_s": 0.1, "pickup_jitter_s": 0.04, "pickup_delay_s": 0.05, "look_ahead_frames": 2,
                    "control_period_s": 0.02, "blend_frames": 8, "position_halflife_s": 0.6, "max_speed_mps": 1.8,
                    "walk_band_mps": [0.8, 1.3], "max_accel_lateral_mps2": 1.2},
           "arm_tracking_lag_s": 0.03}  # fmt: skip
    path = tmp_path / "params.json"
    path.write_text(json.dumps(cal))
    m = ExecutorModel.load(path)
    assert m.command_delay_s == pytest.approx(0.05 + 0.02 + 0.05 + 0.04)
    assert m.velocity_lag_s == pytest.approx(spring_equivalent_lag(0.6, 0.1))
    assert (m.max_speed_mps, m.walk_band_mps, m.max_accel_lateral_mps2, m.arm_tracking_lag_s) == (1.8, (0.8, 1.3), 1.2, 0.03)
    assert executor_model_for(str(path)) == m
    # The defaults are SONIC's: an empty calibration is the default model.
    m0 = ExecutorModel.from_calibration({}, name="sonic")
    assert m0.velocity_lag_s == pytest.approx(SONIC_EXECUTOR.velocity_lag_s, abs=1e-3)
    assert m0.with_values(velocity_lag_s=SONIC_EXECUTOR.velocity_lag_s) == SONIC_EXECUTOR


@pytest.mark.parametrize("bad", [{"base": {"position_halflife_s": 0}}, {"base": {"max_speed_mps": "fast"}}, {"base": []}, [1]])
def test_bad_calibrations_are_typed_errors(bad):
    with pytest.raises(ExecutorModelError):
        ExecutorModel.from_calibration(bad)


def test_unreadable_calibration_file_and_unknown_kind(tmp_path):
    with pytest.raises(ExecutorModelError, match="cannot read"):
        ExecutorModel.load(tmp_path / "missing.json")
    with pytest.raises(ExecutorModelError, match="sonic"):
        executor_model_for("fast-robot")
    with pytest.raises(ExecutorModelError, match="velocity_lag_s"):
        ExecutorModel(velocity_lag_s=-0.1)


def test_small_step_follows_dead_time_then_first_order_lag():
    """A 0.3 m/s command well inside the envelope: nothing moves for the dead time, then v = v_c (1 - e^(-t'/tau))."""
    lim = SONIC_EXECUTOR.base_limits()
    m = lim.executor
    # A far goal: navigation's law asks for the full cap; a cap of 0.3 m/s keeps the step small.
    small = BaseMotionLimits(max_speed_mps=0.3, max_accel_mps2=lim.max_accel_mps2, command_latency_s=lim.command_latency_s,
                             executor=m.with_values(max_speed_mps=0.3, slow_walk_band_mps=(0.0, 0.8)))  # fmt: skip
    goal = np.array([20.0, 0.0])
    for t in (0.1, 0.3, 0.5, 0.9):
        _, v = predict_pursuit(np.zeros(2), None, goal, t, small, yaw_rad=0.0)
        expected = 0.0 if t <= m.command_delay_s else 0.3 * (1.0 - math.exp(-(t - m.command_delay_s) / m.velocity_lag_s))
        assert v[0] == pytest.approx(expected, abs=0.02)
        assert abs(v[1]) < 1e-9


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, 2.5])
@pytest.mark.parametrize("goal", [(4.0, 0.0), (0.0, 3.0), (-3.0, -2.0)])
def test_predicted_base_respects_the_envelope_and_the_cap(yaw, goal):
    lim = SONIC_EXECUTOR.base_limits()
    m = lim.executor
    dt = 0.02
    p, v = pursuit_trajectory(np.zeros(2), None, np.array(goal), 4.5, lim, dt_s=dt, yaw_rad=yaw)  # (n + 1, 2) each
    assert np.all(np.hypot(v[:, 0], v[:, 1]) <= m.max_speed_mps + 1e-9)
    a = np.diff(v, axis=0) / dt
    fwd = math.cos(yaw) * a[:, 0] + math.sin(yaw) * a[:, 1]
    lat = -math.sin(yaw) * a[:, 0] + math.cos(yaw) * a[:, 1]
    assert np.all(fwd >= -m.max_accel_backward_mps2 - 1e-6) and np.all(fwd <= m.max_accel_forward_mps2 + 1e-6)
    assert np.all(np.abs(lat) <= m.max_accel_lateral_mps2 + 1e-6)
    # The position integrates the velocity (trapezoidal rule).
    np.testing.assert_allclose(np.diff(p, axis=0), 0.5 * (v[1:] + v[:-1]) * dt, atol=1e-12)
    prev_p = p[-1]
    # And it arrives: 4.5 s is enough for these distances at 2 m/s with 1.5 m/s^2.
    assert np.hypot(*(prev_p - np.array(goal))) < 0.15


def test_the_ideal_model_keeps_the_old_limits():
    lim = IDEAL_EXECUTOR.base_limits()
    assert lim == BaseMotionLimits()  # the ideal stand-in is what the limits alone describe
    assert PipelineConfig().planner.limits.executor == SONIC_EXECUTOR
    assert pipeline_config_for_executor(IDEAL_EXECUTOR).planner.limits == BaseMotionLimits()


def test_navigation_uses_the_executors_speed_bands():
    """SONIC clamps WALK to 0.8-1.5 m/s: a 1.8 m/s command must be RUN there, and stays WALK for the ideal stand-in."""
    cfg = TargetConfig()
    T = make_transform(np.eye(3), np.zeros(3))
    goal = np.array([1.08 + cfg.arrive_tolerance_m, 0.0])  # sqrt(2 * 1.5 * 1.08) = 1.8 m/s
    sonic = nav_command(T, goal, 0.0, cfg, SONIC_EXECUTOR.base_limits())
    assert sonic.speed_mps == pytest.approx(1.8) and sonic.mode == LocomotionMode.RUN
    ideal = nav_command(T, np.array([0.324 + cfg.arrive_tolerance_m, 0.0]), 0.0, cfg, IDEAL_EXECUTOR.base_limits())
    assert ideal.speed_mps == pytest.approx(1.8) and ideal.mode == LocomotionMode.WALK


def test_navigation_brakes_for_the_lag_so_the_modelled_base_stops_near_the_goal():
    """Closed loop of nav_command on the model's base: the base running at the goal stops close to it (a law that
    brakes on the distance alone runs a lagging base far past it)."""
    lim = SONIC_EXECUTOR.base_limits()
    m = lim.executor
    cfg = TargetConfig()
    dt = 0.02
    delay = int(round(m.command_delay_s / dt))
    p, v, v_ref = np.zeros(2), np.zeros(2), np.zeros(2)
    queue = [np.zeros(2)] * delay
    goal = np.array([3.0, 0.0])
    overshoot = 0.0
    for _ in range(300):
        nav = nav_command(make_transform(np.eye(3), np.array([p[0], p[1], 0.8])), goal, 0.0, cfg, lim, v_world_base_xy=v)
        speed = m.realised_speed(nav.speed_mps, {LocomotionMode.SLOW_WALK: m.slow_walk_band_mps, LocomotionMode.WALK:
                                 m.walk_band_mps, LocomotionMode.RUN: m.run_band_mps}.get(nav.mode, (0.0, 0.0)))  # fmt: skip
        queue.append(np.asarray(nav.movement_world[:2]) * speed)
        cmd = queue.pop(0)
        v_ref = v_ref + (1.0 - math.exp(-dt / m.velocity_lag_s)) * (cmd - v_ref)
        a = np.clip((v_ref - v) / dt, -m.max_accel_backward_mps2, m.max_accel_forward_mps2)
        v_new = v + a * dt
        p = p + 0.5 * (v + v_new) * dt
        v = v_new
        overshoot = max(overshoot, p[0] - goal[0])
    assert abs(p[0] - goal[0]) < 0.15
    assert overshoot < 0.25


class _Everywhere:
    """A reach region that contains every point (isolates the base and height logic of the planner)."""

    def contains(self, p_pelvis):
        return True

    def distance_outside(self, p_pelvis):
        return 0.0


def _low_crossing(t_s, x_m, y_m, z_m):
    from pipeline.estimation.prediction import Crossing

    return Crossing(t_s, np.array([x_m, y_m, z_m]), np.array([-8.0, 0.0, -1.0]), True, True, z_m)


def test_a_sonic_plan_keeps_the_standing_pelvis_height_an_ideal_one_squats():
    """SONIC ignores `height` while walking: a contact is planned at the standing height, not a squat, and with the
    contact-drop limit on, one lower than the arm reaches from there (0.70 m: 0.25 m below the template's 0.95 m)
    is no plan; the ideal stand-in squats."""
    from pipeline.planning.base_motion import BasePose
    from pipeline.planning.intercept import InterceptPlanner, PlannerConfig

    pose = BasePose(0.0, 0.0, 0.0)
    low, mid = _low_crossing(1.2, 0.4, -0.7, 0.70), _low_crossing(1.2, 0.4, -0.7, 0.88)
    sonic_cfg = PlannerConfig(limits=SONIC_EXECUTOR.base_limits(), max_contact_drop_m=0.12)
    template_z = SONIC_EXECUTOR.standing_pelvis_height_m + sonic_cfg.r_hit_m[2]
    assert template_z - 0.70 > sonic_cfg.max_contact_drop_m >= template_z - 0.88
    sonic_low = InterceptPlanner(_Everywhere(), sonic_cfg).update(0.0, [low], pose, hit_height_m=0.95)
    sonic_mid = InterceptPlanner(_Everywhere(), sonic_cfg).update(0.0, [mid], pose, hit_height_m=0.95)
    ideal = InterceptPlanner(_Everywhere(), PlannerConfig(limits=IDEAL_EXECUTOR.base_limits())).update(
        0.0, [low], pose, hit_height_m=0.95)
    assert not sonic_low.valid and "below the contact template" in sonic_low.reasons[0]
    assert sonic_mid.valid and sonic_mid.base_height_m == pytest.approx(SONIC_EXECUTOR.standing_pelvis_height_m)
    assert ideal.valid and ideal.base_height_m < 0.6  # 0.70 m contact - 0.165 m template: a squat to the 0.55 m floor


def test_the_planner_rejects_a_base_move_the_lagging_base_cannot_make():
    """1.9 m sideways in 2.3 s: a lag-free trapezoid at 2 m/s and 1.5 m/s^2 needs 2 sqrt(1.9 / 1.5) = 2.25 s, but the
    model's dead time and lag leave the base short, and the planner judges the reach from where it gets to."""
    from pipeline.planning.base_motion import BasePose, check_base_motion
    from pipeline.planning.intercept import InterceptPlanner, PlannerConfig

    lim = SONIC_EXECUTOR.base_limits()
    no_lag = BaseMotionLimits(max_speed_mps=2.0, max_accel_mps2=1.5, command_latency_s=0.0)
    pose = BasePose(0.0, 0.0, 0.0)
    target = np.array([0.0, -1.9])
    assert check_base_motion(pose, target, 0.0, 2.3, no_lag).feasible  # a lag-free base makes it
    p_end, _ = predict_pursuit(np.zeros(2), None, target, 2.3, lim, yaw_rad=0.0)
    assert np.hypot(*(p_end - target)) > 0.05  # the modelled SONIC base does not

    class _Near:
        """Reach: 5 cm around the contact template only."""

        def contains(self, p):
            from pipeline.robot import CONTACT_TEMPLATE_M

            return float(np.hypot(*(np.asarray(p)[:2] - np.asarray(CONTACT_TEMPLATE_M)[:2]))) < 0.05

        def distance_outside(self, p):
            return 1.0

    from pipeline.planning.intercept import base_placement, desired_yaw

    cfg = PlannerConfig(limits=lim, yaw_band_rad=0.0, reaction_window_s=(0.25, 2.5))
    crossing = _low_crossing(2.3, 0.3359, -0.6976 - 1.9, 0.95)
    psi = desired_yaw(crossing.p_world, crossing.v_world, cfg)
    p_base, _ = base_placement(crossing.p_world, psi, cfg)
    assert np.allclose(p_base[:2], target, atol=1e-6)
    plan = InterceptPlanner(_Near(), cfg).update(0.0, [crossing], pose, hit_height_m=0.95)
    assert not plan.valid and "outside the arm's reach" in plan.reasons[0]  # judged from where the lagging base gets to
    plan_no_lag = InterceptPlanner(_Near(), PlannerConfig(limits=no_lag, yaw_band_rad=0.0, reaction_window_s=(0.25, 2.5))).update(
        0.0, [crossing], pose, hit_height_m=0.95)
    assert plan_no_lag.valid
