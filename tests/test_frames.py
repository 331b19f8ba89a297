"""Tests for pipeline.frames' SE(3) geodesic against closed-form screw motions."""
import math

import numpy as np
import pytest

from pipeline.frames import interpolate_pose, make_transform, quat_wxyz_to_matrix, rot_z, se3_exp, se3_log, so3_exp, so3_log


def _rot(axis, angle):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return quat_wxyz_to_matrix(np.array([math.cos(angle / 2), *(math.sin(angle / 2) * axis)]))


def test_midpoint_of_a_pure_rotation_is_the_half_angle_about_the_same_axis():
    for axis, angle in [((0, 0, 1), 1.0), ((1, 2, -0.5), 2.5), ((0, 1, 0), math.pi - 1e-3), ((1, 0, 0), 1e-7)]:
        A = make_transform(np.eye(3), np.zeros(3))
        B = make_transform(_rot(axis, angle), np.zeros(3))
        mid = interpolate_pose(A, B, 0.5)
        np.testing.assert_allclose(mid[:3, :3], _rot(axis, angle / 2), atol=1e-9)
        np.testing.assert_allclose(mid[:3, 3], 0.0, atol=1e-12)


def test_a_pure_translation_moves_linearly():
    R = _rot((1, 1, 0), 0.7)
    A = make_transform(R, np.array([1.0, -2.0, 0.5]))
    B = make_transform(R, np.array([3.0, 2.0, -0.5]))
    for s in (0.0, 0.25, 0.5, 1.0):
        T = interpolate_pose(A, B, s)
        np.testing.assert_allclose(T[:3, :3], R, atol=1e-12)
        np.testing.assert_allclose(T[:3, 3], (1 - s) * A[:3, 3] + s * B[:3, 3], atol=1e-12)


def test_rotation_about_an_offset_axis_stays_on_the_circle():
    """B is A turned by theta about the vertical axis through c: every intermediate pose is A turned by
    s theta about that same axis (a screw with zero pitch), so its origin lies on the arc, not the chord."""
    c, theta = np.array([0.5, -1.0, 0.0]), 1.2
    A = make_transform(_rot((1, 0, 1), 0.3), np.array([1.5, -1.0, 0.8]))

    def turned(angle):
        M = make_transform(rot_z(angle), c - rot_z(angle) @ c)
        return M @ A

    B = turned(theta)
    for s in (0.25, 0.5, 0.75):
        np.testing.assert_allclose(interpolate_pose(A, B, s), turned(s * theta), atol=1e-9)
    assert np.linalg.norm(interpolate_pose(A, B, 0.5)[:2, 3] - c[:2]) == pytest.approx(1.0)  # radius kept


def test_screw_about_z_turns_and_advances_in_proportion():
    theta, h = 2.0, 0.6  # a turn with an advance h along the axis
    A = np.eye(4)
    B = make_transform(rot_z(theta), np.array([0.0, 0.0, h]))
    for s in (0.1, 0.5, 0.9):
        np.testing.assert_allclose(interpolate_pose(A, B, s), make_transform(rot_z(s * theta), np.array([0, 0, s * h])), atol=1e-12)


def test_ends_and_clipping():
    A = make_transform(_rot((0, 1, 1), 0.4), np.array([0.1, 0.2, 0.3]))
    B = make_transform(_rot((1, -1, 0), 2.0), np.array([-1.0, 0.5, 2.0]))
    np.testing.assert_allclose(interpolate_pose(A, B, 0.0), A, atol=1e-12)
    np.testing.assert_allclose(interpolate_pose(A, B, 1.0), B, atol=1e-9)
    np.testing.assert_allclose(interpolate_pose(A, B, 1.7), B, atol=1e-9)
    np.testing.assert_allclose(interpolate_pose(A, B, -0.3), A, atol=1e-12)


def test_log_and_exp_are_inverse():
    rng = np.random.default_rng(3)
    for _ in range(50):
        w = rng.normal(size=3)
        w *= rng.uniform(0.0, math.pi - 1e-3) / np.linalg.norm(w)
        np.testing.assert_allclose(so3_log(so3_exp(w)), w, atol=1e-9)
        v = rng.normal(size=3)
        v2, w2 = se3_log(se3_exp(v, w))
        np.testing.assert_allclose(np.concatenate([v2, w2]), np.concatenate([v, w]), atol=1e-8)
