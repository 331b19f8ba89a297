"""Camera geometry: projection round trip, Jacobian vs finite differences, range-dependent covariance."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.frames import make_transform, rot_z
from pipeline.perception.geometry import (
    CameraIntrinsics,
    CameraMount,
    GeometryError,
    backproject_pixel,
    d455_depth_sigma_m,
    measurement_in_frame,
    project_point,
)

INTR = CameraIntrinsics.d455(848, 480)


def test_d455_noise_matches_reference_numbers():
    assert d455_depth_sigma_m(2.0) == pytest.approx(0.0075, abs=0.0005)
    assert d455_depth_sigma_m(4.0) == pytest.approx(0.030, abs=0.001)
    assert d455_depth_sigma_m(8.0) == pytest.approx(4 * d455_depth_sigma_m(4.0))


def test_d455_intrinsics_have_the_documented_fov():
    assert np.rad2deg(2 * np.arctan(INTR.width / 2 / INTR.fx)) == pytest.approx(86.0)
    assert np.rad2deg(INTR.vfov_rad) == pytest.approx(56.0, abs=1.5)


@settings(max_examples=50, deadline=None)
@given(st.floats(0, 848), st.floats(0, 480), st.floats(0.4, 20))
def test_backprojection_inverts_projection(u, v, z):
    p = backproject_pixel(u, v, z, INTR)
    assert p[2] == pytest.approx(z)
    uu, vv = project_point(p, INTR)
    assert uu == pytest.approx(u, abs=1e-9) and vv == pytest.approx(v, abs=1e-9)


def test_full_mapping_jacobian_matches_finite_differences():
    T = make_transform(rot_z(0.4) @ CameraMount().T_parent_camera()[:3, :3], np.array([1.0, 2.0, 1.3]))
    u, v, z = 500.0, 200.0, 6.0
    sig = (1.0, 1.0, 0.1)
    _, R = measurement_in_frame(u, v, z, sig, INTR, T)
    eps = np.array([1e-4, 1e-4, 1e-6])
    J = np.zeros((3, 3))
    base = np.array([u, v, z])
    for i in range(3):
        d = np.zeros(3)
        d[i] = eps[i]
        plus, _ = measurement_in_frame(*(base + d), sig, INTR, T)
        minus, _ = measurement_in_frame(*(base - d), sig, INTR, T)
        J[:, i] = (plus - minus) / (2 * eps[i])
    np.testing.assert_allclose(R, J @ np.diag(np.square(sig)) @ J.T, rtol=1e-6, atol=1e-12)


def test_covariance_grows_with_range():
    T = np.eye(4)
    sizes = []
    for z in (1.0, 2.0, 4.0, 8.0):
        _, R = measurement_in_frame(600.0, 300.0, z, (1.0, 1.0, d455_depth_sigma_m(z)), INTR, T)
        sizes.append(np.linalg.eigvalsh(R)[-1])
        # Lateral sigma of a pixel error scales linearly with range: Z / f per pixel.
        assert np.sqrt(R[0, 0]) >= z / INTR.fx * 0.999
    assert all(a < b for a, b in zip(sizes, sizes[1:]))


def test_head_mount_looks_forward_and_slightly_down():
    R = CameraMount(pitch_down_rad=0.2).T_parent_camera()[:3, :3]
    optical_axis_in_body = R[:, 2]
    assert optical_axis_in_body[0] == pytest.approx(np.cos(0.2))
    assert optical_axis_in_body[2] == pytest.approx(-np.sin(0.2))
    np.testing.assert_allclose(R[:, 0], [0, -1, 0], atol=1e-12)  # image x points to the robot's right
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_bad_inputs_raise_typed_errors():
    with pytest.raises(GeometryError, match="depth"):
        backproject_pixel(1.0, 2.0, 0.0, INTR)
    with pytest.raises(GeometryError, match="finite"):
        backproject_pixel(np.nan, 2.0, 1.0, INTR)
    with pytest.raises(GeometryError, match="focal"):
        CameraIntrinsics(fx=-1, fy=1, cx=0, cy=0, width=10, height=10)
    with pytest.raises(GeometryError, match="sigmas"):
        measurement_in_frame(1, 1, 1, (-1, 1, 1), INTR, np.eye(4))
