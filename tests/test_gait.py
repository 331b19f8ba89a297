"""Tests for sim/gait.py: planted feet, leg IK, step limits, the LIPM pelvis motion."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.kinematics.g1 import G1Kinematics
from sim.g1_model import resolve_g1_mjcf
from sim.gait import BaseReference, GaitError, GaitGenerator
from sim.gait_harness import walk

SIDES = ("left", "right")


@pytest.fixture(scope="module")
def kin() -> G1Kinematics:
    return G1Kinematics.from_mjcf(resolve_g1_mjcf().path)


@pytest.fixture(scope="module")
def walk_3m(kin):
    """Walk straight ahead at 1 m/s until the pelvis has covered 3 m, sampled at 250 Hz."""
    gait = GaitGenerator(kin)
    samples = walk(gait, lambda t: (np.array([1.0, 0.0]), None), 3.6, dt=0.004)
    assert samples[-1].gait.T_world_pelvis[0, 3] > 3.0
    return gait, samples


def _fk_feet(kin, gait, sample):
    q = gait.apply_legs(kin.ready_q(), sample.gait.q_legs)
    poses = kin.forward(q, T_world_pelvis=sample.gait.T_world_pelvis,
                        frames=("left_ankle_roll_link", "right_ankle_roll_link"))  # fmt: skip
    return {s: poses[f"{s}_ankle_roll_link"] for s in SIDES}


def test_planted_foot_slips_less_than_1cm_while_the_pelvis_walks_3m(kin, walk_3m):
    # The foot the robot stands on, from forward kinematics of the leg joints the gait outputs (what the
    # simulator would apply), must not move from touchdown to lift-off.
    gait, samples = walk_3m
    anchors: dict[str, np.ndarray | None] = {s: None for s in SIDES}
    worst, stances = 0.0, 0
    for sample in samples:
        feet = _fk_feet(kin, gait, sample)
        for side in SIDES:
            planted = sample.gait.stance in ("double", side)
            if not planted:
                anchors[side] = None
                continue
            p = feet[side][:3, 3]
            if anchors[side] is None:
                anchors[side] = p.copy()
                stances += 1
            worst = max(worst, float(np.linalg.norm(p - anchors[side])))
    assert stances >= 8  # it really stepped
    assert worst < 0.01


def test_leg_ik_reaches_the_feet(kin, walk_3m):
    gait, samples = walk_3m
    errors = []
    for sample in samples[::5]:
        feet = _fk_feet(kin, gait, sample)
        targets = {"left": sample.gait.T_world_left_foot, "right": sample.gait.T_world_right_foot}
        errors += [float(np.linalg.norm(feet[s][:3, 3] - targets[s][:3, 3])) for s in SIDES]
    errors = np.array(errors)
    steady = errors[len(errors) // 3 :]  # after the first 1.2 s (start-up)
    # The bent-knee double support leaves the rear foot near the ankle-pitch limit late in stance: about 1 mm.
    assert np.percentile(steady, 95) < 2e-3, np.percentile(steady, [95, 99, 100])
    # Up to a few mm in the start-up steps, where the rear ankle's pitch limit (-0.87 rad, the model's) stops a flat
    # foot far behind the accelerating pelvis (a real foot would lift its heel).
    assert errors.max() < 1e-2, errors.max()
    q = np.array([s.gait.q_legs for s in samples])
    assert np.all(q >= gait._q_lo - 1e-9) and np.all(q <= gait._q_hi + 1e-9)


def test_step_length_and_timing_limits_hold(kin, walk_3m):
    gait, samples = walk_3m
    cfg = gait.config
    # Touchdowns: where a foot's planted position changes.
    touchdowns = []
    last = {s: None for s in SIDES}
    for sample in samples:
        for side in SIDES:
            T = sample.gait.T_world_left_foot if side == "left" else sample.gait.T_world_right_foot
            if sample.gait.stance in ("double", side):
                if last[side] is None or np.linalg.norm(T[:2, 3] - last[side]) > 1e-6:
                    touchdowns.append((sample.gait.t_s, side, T[:2, 3].copy()))
                last[side] = T[:2, 3].copy()
    touchdowns = [td for td in touchdowns if td[0] > 0.01]
    assert len(touchdowns) >= 8
    for (t0, s0, p0), (t1, s1, p1) in zip(touchdowns, touchdowns[1:]):
        assert s0 != s1  # feet alternate
        assert cfg.min_step_time_s - 0.01 <= t1 - t0 <= cfg.step_time_slow_s + 0.01
        assert abs(p1[0] - p0[0]) <= cfg.max_step_length_m + 1e-9
        assert cfg.min_foot_separation_m - 1e-9 <= abs(p1[1] - p0[1]) <= gait.stance_width_m + cfg.max_lateral_step_m + 1e-9
    # Faster means shorter steps in time, and never below the floor.
    assert gait.step_time_s(2.0) < gait.step_time_s(1.0) < gait.step_time_s(0.2)
    assert gait.step_time_s(10.0) == pytest.approx(cfg.min_step_time_s)


def test_pelvis_sways_towards_the_stance_foot_and_bobs(kin, walk_3m):
    gait, samples = walk_3m
    steady = [s for s in samples if s.gait.t_s > 2.0]
    lateral = np.array([s.gait.T_world_pelvis[1, 3] for s in steady])
    z = np.array([s.gait.T_world_pelvis[2, 3] for s in steady])
    # LIPM sway with a 0.24 m stance and 0.37 s steps: +/-(w/2)(1 - 1/cosh(omega T / 2)), about 2.5 cm.
    assert 0.02 < np.ptp(lateral) < 0.10
    stance_left = [s.gait.T_world_pelvis[1, 3] for s in steady if s.gait.stance == "left" and 0.4 < s.gait.swing_phase < 0.6]
    stance_right = [s.gait.T_world_pelvis[1, 3] for s in steady if s.gait.stance == "right" and 0.4 < s.gait.swing_phase < 0.6]
    assert np.mean(stance_left) > np.mean(stance_right)
    assert 0.005 < np.ptp(z) < 0.08
    assert z.max() <= gait.pelvis_height_cap_m() + 1e-9


def test_standing_still_takes_no_steps(kin):
    gait = GaitGenerator(kin)
    samples = walk(gait, lambda t: (np.zeros(2), None), 1.0, dt=0.004)
    assert samples[-1].gait.step_count == 0
    assert all(s.gait.stance == "double" for s in samples)


def test_bad_reference_is_rejected(kin):
    gait = GaitGenerator(kin)
    with pytest.raises(GaitError):
        gait.update(0.1, BaseReference(p_world_xy=np.array([np.nan, 0.0]), yaw_rad=0.0))
    with pytest.raises(GaitError):
        gait.update(0.1, BaseReference(p_world_xy=np.zeros(2), yaw_rad=0.0, height_m=1.5))
    gait.update(0.2, BaseReference(p_world_xy=np.zeros(2), yaw_rad=0.0))
    with pytest.raises(GaitError):
        gait.update(0.1, BaseReference(p_world_xy=np.zeros(2), yaw_rad=0.0))
