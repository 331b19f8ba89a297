"""The SONIC-faithful executor: base response against the spring's analytic solution, the G1 envelope, SONIC's servo law."""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from pipeline.sonic.protocol import PlannerMessage
from sim.sonic_arms import MOTOR_4010, MOTOR_5020, NATURAL_FREQ_RADPS, TorqueSpeedLimiter, configure_servos, torque_bounds
from sim.sonic_base import SONIC_DEFAULT_HEIGHT_M, SonicBase, SonicBaseConfig, SonicBaseError, spring_rate

DT = 0.001


def _msg(mode: int, direction=(1.0, 0.0), speed: float = -1.0, facing=(1.0, 0.0), height: float = -1.0) -> PlannerMessage:
    return PlannerMessage(mode=mode, movement=np.array([*direction, 0.0]), facing=np.array([*facing, 0.0]),
                          speed=speed, height=height)  # fmt: skip


def _run(base: SonicBase, schedule, duration_s: float, resend_period_s: float = 0.01):
    """Step a base for duration_s, (re)sending the message schedule(t) every resend_period_s; returns arrays."""
    n = int(round(duration_s / DT))
    out = {k: np.zeros(n) for k in ("t", "vx", "vy", "px", "py", "yaw", "rate", "h")}
    next_send = 0.0
    for k in range(n):
        t = k * DT
        if t + 1e-12 >= next_send:
            msg = schedule(t)
            if msg is not None:
                base.receive(msg, t)
            next_send += resend_period_s
        base.step(t, DT)
        out["t"][k] = t + DT
        out["vx"][k], out["vy"][k] = base.v_xy
        out["px"][k], out["py"][k] = base.p_xy
        out["yaw"][k], out["rate"][k], out["h"][k] = base.yaw_rad, base.yaw_rate_radps, base.height_m
    return out


def test_step_command_follows_the_springs_analytic_response():
    """From rest, one slow-walk command received at 0.2 s: the planner ticks at 0.25 s (phase 0.05 s), the plan
    starts two 50 Hz frames later (0.29 s) and is cross-faded in over 8 frames (0.16 s). The root spring tracks a
    target moving at v_c from the root, e(0) = 0, e'(0) = -v_c, so e(s) = -v_c s exp(-y s) and
    v(s) = v_c (1 - (1 - y s) exp(-y s)); the cross-fade from rest scales it by w(s) = min(s / 0.16, 1)."""
    cfg = SonicBaseConfig(planner_phase_s=0.05, pickup_jitter_s=0.0, replan_interval_s=10.0)  # no periodic replan
    base = SonicBase(cfg)
    v_c = 0.3
    out = _run(base, lambda t: _msg(1, speed=v_c) if t >= 0.2 - 1e-9 else None, 2.5)
    y = spring_rate(0.8)
    s = np.maximum(out["t"] - 0.29, 0.0)
    w = np.minimum(s / 0.16, 1.0)
    v_expected = w * v_c * (1.0 - (1.0 - y * s) * np.exp(-y * s))
    np.testing.assert_allclose(out["vx"], v_expected, atol=2e-4)
    p_expected = np.concatenate([[0.0], np.cumsum(0.5 * (v_expected[1:] + v_expected[:-1]) * DT)])
    p_expected += 0.5 * v_expected[0] * DT
    np.testing.assert_allclose(out["px"], p_expected, atol=1e-3)
    assert np.all(out["vx"][out["t"] < 0.29] == 0.0)  # nothing moves before the plan starts
    # The spring overshoots the command by exp(-2) at s = 2 / y and settles on it.
    assert out["vx"].max() == pytest.approx(v_c * (1 + math.exp(-2.0)), rel=2e-3)
    np.testing.assert_allclose(out["vy"], 0.0, atol=1e-12)


def test_speed_bands_clamp_the_command():
    """WALK is clamped to 0.8-1.5 m/s and RUN to 1.5-3.0 (SONIC's gamepad); the G1's 2.0 m/s caps the rest."""
    for mode, speed, settled in ((2, 2.4, 1.5), (2, 0.3, 0.8), (3, 3.0, 2.0), (1, -1.0, 0.2)):
        base = SonicBase(SonicBaseConfig(seed=3))
        out = _run(base, lambda t: _msg(mode, speed=speed), 6.0)
        assert out["vx"][-1] == pytest.approx(settled, rel=0.01), (mode, speed)


def test_speed_acceleration_and_yaw_limits_hold():
    """A run at 3 m/s, then random commands (every mode, direction and facing, each held 0.2-1.5 s): speed <= 2.0 m/s, body-frame
    acceleration inside 2.5 forward / 1.5 backward and sideways, yaw rate <= 2 rad/s, yaw acceleration <= 16.3."""
    cfg = SonicBaseConfig(seed=7)
    base = SonicBase(cfg)
    rng = np.random.default_rng(5)
    schedule = [(0.0, _msg(3, speed=3.0))]
    t = 3.0
    while t < 20.0:
        a, f = rng.uniform(-math.pi, math.pi, 2)
        msg = _msg(int(rng.integers(0, 4)), (math.cos(a), math.sin(a)), float(rng.uniform(0.0, 4.0)), (math.cos(f), math.sin(f)))
        schedule.append((t, msg))
        t += float(rng.uniform(0.2, 1.5))
    starts = np.array([s for s, _ in schedule])
    out = _run(base, lambda t: schedule[int(np.searchsorted(starts, t, side="right")) - 1][1], 20.0)
    speed = np.hypot(out["vx"], out["vy"])
    assert speed.max() <= cfg.max_speed_mps + 1e-9
    assert speed.max() > 1.9  # the envelope is reached, not avoided
    ax, ay = np.diff(out["vx"]) / DT, np.diff(out["vy"]) / DT
    yaw = out["yaw"][:-1]  # the envelope is applied in the pelvis frame of the step's start
    a_fwd = np.cos(yaw) * ax + np.sin(yaw) * ay
    a_lat = -np.sin(yaw) * ax + np.cos(yaw) * ay
    # The speed cap may shorten a step's velocity change; it never lengthens it.
    assert a_fwd.max() <= cfg.max_accel_forward_mps2 + 1e-6
    assert a_fwd.min() >= -cfg.max_accel_backward_mps2 - 1e-6
    assert np.abs(a_lat).max() <= cfg.max_accel_lateral_mps2 + 1e-6
    assert np.abs(out["rate"]).max() <= cfg.max_yaw_rate_radps + 1e-9
    assert np.abs(np.diff(out["rate"]) / DT).max() <= cfg.max_yaw_accel_radps2 + 1e-6


def test_height_counts_only_in_squat_and_kneel_modes():
    """SONIC's planner uses `height` only in modes with variable height; walking keeps the clip's height."""
    walk = _run(SonicBase(), lambda t: _msg(2, speed=1.0, height=0.55), 3.0)
    np.testing.assert_allclose(walk["h"], SONIC_DEFAULT_HEIGHT_M, atol=1e-12)
    squat = _run(SonicBase(), lambda t: _msg(4, height=0.6), 6.0)
    assert squat["h"][-1] == pytest.approx(0.6, abs=2e-3)
    assert np.all(np.abs(np.hypot(squat["vx"], squat["vy"])) < 1e-12)  # squatting does not walk
    kneel = _run(SonicBase(), lambda t: _msg(5, height=0.6), 6.0)
    assert kneel["h"][-1] == pytest.approx(0.4, abs=2e-3)  # kneeling heights are 0.2-0.4 m


def test_no_message_for_a_second_stops_the_base():
    out = _run(SonicBase(SonicBaseConfig(seed=2)), lambda t: _msg(2, speed=1.0) if t < 1.0 else None, 6.0)
    assert abs(out["vx"][900]) > 0.5
    assert np.hypot(out["vx"][-1], out["vy"][-1]) < 0.05


def test_bad_parameters_are_rejected():
    with pytest.raises(SonicBaseError, match="position_halflife_s"):
        SonicBaseConfig(position_halflife_s=0.0)
    with pytest.raises(SonicBaseError, match="walk_band_mps"):
        SonicBaseConfig(walk_band_mps=(1.5, 0.8))


# --- servo law -----------------------------------------------------------------------------------
def _single_joint(motor, timestep: float = 1e-4, joint_range: float = 10.0):
    """A hinge whose only inertia is the motor's armature, under SONIC's servo law."""
    xml = f"""<mujoco><compiler angle="radian"/><option timestep="{timestep}" gravity="0 0 0" integrator="implicitfast"/>
      <worldbody><body><joint name="j" type="hinge" axis="0 0 1" armature="{motor.armature_kgm2}"
        range="{-joint_range} {joint_range}"/>
        <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-9 1e-9 1e-9"/></body></worldbody>
      <actuator><position name="a" joint="j" kp="1"/></actuator></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    configure_servos(model, ["j"], np.array([0]), np.array([0]), [motor])
    return model, mujoco.MjData(model), TorqueSpeedLimiter(np.array([0]), np.array([0]), [motor])


@pytest.mark.parametrize("motor", [MOTOR_5020, MOTOR_4010])
def test_servo_step_response_is_second_order_with_wn_2pi10_and_zeta_2(motor):
    """J q'' = kp (r - q) - kd q' with kp = J wn^2, kd = 2 zeta J wn: q(t) = r (1 + (s2 e^{s1 t} - s1 e^{s2 t}) / (s1 - s2)),
    s1,2 = -wn (zeta -+ sqrt(zeta^2 - 1)). A 0.05 rad step stays far inside the torque-speed curve."""
    model, data, limiter = _single_joint(motor)
    wn, zeta, r = NATURAL_FREQ_RADPS, 2.0, 0.05
    assert motor.kp == pytest.approx(motor.armature_kgm2 * (2 * math.pi * 10) ** 2)
    s1, s2 = -wn * (zeta - math.sqrt(zeta**2 - 1)), -wn * (zeta + math.sqrt(zeta**2 - 1))
    data.ctrl[0] = r
    ts, qs = [], []
    for _ in range(3000):
        limiter.apply(model, data)
        mujoco.mj_step(model, data)
        ts.append(data.time)
        qs.append(data.qpos[0])
    t = np.array(ts)
    expected = r * (1.0 + (s2 * np.exp(s1 * t) - s1 * np.exp(s2 * t)) / (s1 - s2))
    np.testing.assert_allclose(qs, expected, atol=0.01 * r)
    # 63 % of the step after about 1/|s1| (the slow pole dominates an overdamped servo): 37 ms for zeta = 2.
    assert np.interp(1.0 / abs(s1), t, qs) == pytest.approx(r * 0.6, abs=0.1 * r)


@pytest.mark.parametrize("motor", [MOTOR_5020, MOTOR_4010])
def test_torque_speed_curve_and_velocity_limit_hold(motor):
    """A 25 rad step saturates the motor: the torque never leaves stall (1 - w / w0) when driving and the joint
    never passes the no-load speed (the PD alone would run it at kp 25 / kd = 390 rad/s)."""
    model, data, limiter = _single_joint(motor, timestep=2e-4, joint_range=30.0)
    data.ctrl[0] = 25.0
    dq, tau = [], []
    for _ in range(8000):
        limiter.apply(model, data)
        w = float(data.qvel[0])
        mujoco.mj_step(model, data)
        dq.append(w)
        tau.append(float(data.qfrc_actuator[0]))
    dq, tau = np.array(dq), np.array(tau)
    lo, hi = torque_bounds(np.array([motor.stall_torque_nm]), np.array([motor.no_load_speed_radps]), dq)
    assert np.all(tau <= hi + 1e-6) and np.all(tau >= lo - 1e-6)
    assert np.abs(dq).max() <= motor.no_load_speed_radps * 1.001
    assert np.abs(dq).max() > 0.8 * motor.no_load_speed_radps  # the curve is what bounds it, near its end
    assert data.qpos[0] == pytest.approx(25.0, abs=0.05)


def test_arm_joints_stay_under_their_no_load_speeds_in_the_g1(sonic_executor):
    """Violent wrist targets (jumping 0.35 m every 0.15 s) on the full G1: every upper-body joint velocity stays under
    its motor's no-load speed."""
    from pipeline.sonic.protocol import encode_planner

    ex, world = sonic_executor
    ex.reset()
    quats = np.tile([1.0, 0.0, 0.0, 0.0], 3)
    pos_a = np.array([0.25, 0.2, 0.1, 0.35, -0.2, 0.15, 0.05, 0.0, 0.45])
    pos_b = np.array([0.25, 0.2, 0.1, 0.15, -0.45, -0.15, 0.05, 0.0, 0.45])
    peak = np.zeros(len(ex.motors))
    for k in range(120):
        pos = pos_a if (k // 15) % 2 == 0 else pos_b
        msg = PlannerMessage(mode=0, movement=np.zeros(3), facing=np.array([1.0, 0.0, 0.0]), vr_position=pos, vr_orientation=quats)
        ex.receive(encode_planner(msg), world.t_s)
        for _ in range(10):
            world.step(1, pre_step=ex.pre_step)
            peak = np.maximum(peak, np.abs(world.joint_dq()[ex._upper]))
    limits = np.array([m.no_load_speed_radps for m in ex.motors])
    assert np.all(peak <= limits * 1.01), peak / limits
    assert peak.max() > 3.0  # the arm did move fast


@pytest.fixture(scope="module")
def sonic_executor():
    from sim.sonic_executor import SonicExecutor
    from sim.world import SimWorld

    world = SimWorld()
    return SonicExecutor(world), world


# --- executor choice and parameter files ---------------------------------------------------------
def test_executor_choice_and_parameter_files(tmp_path):
    from sim.executor_params import ExecutorParamsError, load_params, make_executor, save_params

    with pytest.raises(ExecutorParamsError, match="choose one of"):
        make_executor("sonics", world=None)
    with pytest.raises(ExecutorParamsError, match="sonic executor only"):
        make_executor("ideal", world=None, params_file=tmp_path / "p.json")
    cfg = SonicBaseConfig(position_halflife_s=0.5, walk_band_mps=(0.8, 1.2))
    save_params(tmp_path / "p.json", cfg, arm_tracking_lag_s=0.01)
    loaded, data = load_params(tmp_path / "p.json")
    assert loaded == cfg and data["arm_tracking_lag_s"] == 0.01
    (tmp_path / "bad.json").write_text('{"base": {"halflife": 0.5}}')
    with pytest.raises(ExecutorParamsError, match="unknown base parameters"):
        load_params(tmp_path / "bad.json")
    (tmp_path / "neg.json").write_text('{"base": {"max_speed_mps": -1}}')
    with pytest.raises(ExecutorParamsError, match="max_speed_mps"):
        load_params(tmp_path / "neg.json")


def test_planner_timing_depends_on_the_reset_count_only():
    """Trial n of an evaluation gets the same planner phase and jitter whatever the earlier trials did."""
    a, b = SonicBase(SonicBaseConfig(seed=1)), SonicBase(SonicBaseConfig(seed=1))
    _run(a, lambda t: _msg(3, speed=2.0), 1.0)  # a busy first trial on a only
    a.reset()
    b.reset()
    out_a = _run(a, lambda t: _msg(2, speed=1.0), 1.5)
    out_b = _run(b, lambda t: _msg(2, speed=1.0), 1.5)
    np.testing.assert_array_equal(out_a["vx"], out_b["vx"])
