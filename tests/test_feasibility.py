"""Tests for sim/feasibility.py: ZMP from Pinocchio's centroidal dynamics and the fall criterion."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from pipeline.frames import GRAVITY_MPS2, make_transform, rot_z
from pipeline.kinematics.g1 import G1Kinematics
from sim.feasibility import (
    FeasibilityError,
    FeasibilityMonitor,
    FootGeometry,
    convex_hull,
    pinocchio_configuration,
    signed_distance_to_polygon,
)
from sim.g1_model import resolve_g1_mjcf
from sim.gait import BaseReference, GaitGenerator, minimum_jerk


@pytest.fixture(scope="module")
def kin() -> G1Kinematics:
    return G1Kinematics.from_mjcf(resolve_g1_mjcf().path)


@pytest.fixture(scope="module")
def standing(kin):
    """Both feet planted under a pelvis at the origin (the gait's standing pose)."""
    gait = GaitGenerator(kin)
    ref = BaseReference(p_world_xy=np.zeros(2), yaw_rad=0.0)
    gait.reset(ref)
    return gait, gait.update(0.0, ref)


def test_static_pose_zmp_is_the_com_ground_projection(kin, standing):
    gait, st = standing
    mon = FeasibilityMonitor(kin)
    q = gait.apply_legs(kin.ready_q(), st.q_legs)
    q_pin = pinocchio_configuration(kin, st.T_world_pelvis, q)
    com = pin.centerOfMass(mon.model, mon.data, q_pin)
    state = mon.evaluate(0.0, q_pin, np.zeros(mon.model.nv), np.zeros(mon.model.nv), st.planted_feet())
    np.testing.assert_allclose(state.p_world_zmp, np.asarray(com)[:2], atol=1e-9)
    assert state.zmp_distance_m < 0.0 and not state.fell


def test_constant_com_acceleration_shifts_the_zmp_by_z_a_over_g(kin, standing):
    # Pure translation of the whole robot (no joint motion, no rotation): the angular momentum about the
    # CoM stays zero, the contact force is m (a + g e_z) through the CoM, so its line meets the ground at
    # p = c_xy - c_z a_xy / (g + a_z).
    gait, st = standing
    mon = FeasibilityMonitor(kin)
    q_pin = pinocchio_configuration(kin, st.T_world_pelvis, gait.apply_legs(kin.ready_q(), st.q_legs))
    com = np.asarray(pin.centerOfMass(mon.model, mon.data, q_pin)).copy()
    for a_lin in ([1.5, 0.0, 0.0], [0.0, -2.0, 0.0], [0.8, 0.6, 1.0]):
        v = np.zeros(mon.model.nv)
        v[:3] = [0.3, -0.2, 0.0]  # a uniform velocity changes nothing
        a = np.zeros(mon.model.nv)
        a[:3] = a_lin  # the base frame is aligned with the world here
        state = mon.evaluate(0.0, q_pin, v, a, st.planted_feet())
        a_lin = np.asarray(a_lin)
        expected = com[:2] - com[2] * a_lin[:2] / (GRAVITY_MPS2 + a_lin[2])
        np.testing.assert_allclose(state.a_world_com, a_lin, atol=1e-9)
        np.testing.assert_allclose(state.dL_com, 0.0, atol=1e-9)
        np.testing.assert_allclose(state.p_world_zmp, expected, atol=1e-9)


def _swing(kin, gait, st, duration_s: float):
    """A forehand-like swing standing still: waist yaw -0.6 -> 0.6 rad, right shoulder pitch -0.4 -> -1.4 rad
    and elbow 0.5 -> 1.3 rad along a minimum-jerk profile of the given duration, sampled at 500 Hz."""
    mon = FeasibilityMonitor(kin)
    q0 = gait.apply_legs(kin.ready_q(), st.q_legs)
    iw, isp, iel = (kin.joint_index(n) for n in ("waist_yaw_joint", "right_shoulder_pitch_joint", "right_elbow_joint"))
    worst = -np.inf
    for k in range(400):
        t = k * 0.002
        s = minimum_jerk((t - 0.1) / duration_s)
        q = q0.copy()
        q[iw], q[isp], q[iel] = -0.6 + 1.2 * s, -0.4 - 1.0 * s, 0.5 + 0.8 * s
        worst = max(worst, mon.update(t, st.T_world_pelvis, q, st.planted_feet()).zmp_distance_m)
    return mon, worst


def test_a_normal_swing_is_not_a_fall(kin, standing):
    mon, worst = _swing(kin, *standing, duration_s=0.5)
    assert not mon.fell
    assert worst < mon.config.zmp_margin_m


def test_a_too_violent_swing_is_a_fall(kin, standing):
    # The same stroke in 0.2 s: its reaction moment (waist and arm accelerating the upper body and the
    # racket) pushes the ZMP out of the double-support polygon for longer than the allowed time.
    mon, worst = _swing(kin, *standing, duration_s=0.2)
    assert mon.fell
    assert worst > 0.1


def test_support_polygon_geometry():
    foot = FootGeometry()
    hull = convex_hull(foot.contact_points_world(make_transform(rot_z(0.3), np.array([1.0, 2.0, 0.035])))[:, :2])
    assert len(hull) == 4
    centre = foot.contact_points_world(make_transform(rot_z(0.3), np.array([1.0, 2.0, 0.035])))[:, :2].mean(axis=0)
    assert signed_distance_to_polygon(centre, hull) < -0.02  # inside, by about the half width
    # 5 cm beyond the toe along the foot's axis
    toe = np.array([1.0, 2.0]) + rot_z(0.3)[:2, :2] @ np.array([foot.toe_x_m + 0.05, 0.0])
    assert signed_distance_to_polygon(toe, hull) == pytest.approx(0.05, abs=1e-9)


def test_time_must_increase(kin, standing):
    gait, st = standing
    mon = FeasibilityMonitor(kin)
    q = gait.apply_legs(kin.ready_q(), st.q_legs)
    mon.update(0.1, st.T_world_pelvis, q, st.planted_feet())
    with pytest.raises(FeasibilityError):
        mon.update(0.1, st.T_world_pelvis, q, st.planted_feet())
    with pytest.raises(FeasibilityError):
        mon.update(0.2, np.full((4, 4), np.nan), q, st.planted_feet())
