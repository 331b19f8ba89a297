"""Camera geometry (paper IV-B): pinhole back-projection, frame chain and Jacobian-propagated covariance.

Conventions: the camera frame is OpenCV's optical frame (x right, y down, z forward, metres);
pixels (u, v) have their origin at the top-left pixel's corner convention of OpenCV
(pixel centres at integer + 0.5 are not assumed: u, v are continuous coordinates consistent
with K). Transforms are named T_<to>_<from>: ``T_world_camera`` maps camera-frame points to
the world (odom) frame.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.frames import make_transform

D455_BASELINE_M = 0.095
D455_SUBPIXEL_PX = 0.08
D455_MIN_RANGE_M = 0.4
D455_DEPTH_HFOV_DEG = 86.0


class GeometryError(ValueError):
    """A camera-geometry input is out of its domain (non-finite, non-positive depth, bad shape)."""


@dataclass(frozen=True, kw_only=True)
class CameraIntrinsics:
    """Pinhole intrinsics of a rectified image.

    fx, fy: focal lengths [px]; cx, cy: principal point [px]; width, height: image size [px].
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        values = (self.fx, self.fy, self.cx, self.cy)
        if not all(np.isfinite(values)) or self.fx <= 0 or self.fy <= 0:
            raise GeometryError(f"intrinsics need finite positive focal lengths, got fx={self.fx}, fy={self.fy}")
        if self.width <= 0 or self.height <= 0:
            raise GeometryError(f"image size must be positive, got {self.width}x{self.height}")

    @property
    def K(self) -> np.ndarray:
        """Camera matrix (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_hfov(cls, width: int, height: int, hfov_deg: float) -> "CameraIntrinsics":
        """Square-pixel intrinsics with the principal point at the image centre."""
        f = (width / 2.0) / np.tan(np.deg2rad(hfov_deg) / 2.0)
        return cls(fx=f, fy=f, cx=width / 2.0, cy=height / 2.0, width=width, height=height)

    @classmethod
    def d455(cls, width: int = 848, height: int = 480) -> "CameraIntrinsics":
        """D455 depth-aligned intrinsics at a given resolution (86 deg horizontal FOV)."""
        return cls.from_hfov(width, height, D455_DEPTH_HFOV_DEG)

    @property
    def vfov_rad(self) -> float:
        """Vertical field of view [rad]."""
        return 2.0 * float(np.arctan(self.height / (2.0 * self.fy)))


def d455_depth_sigma_m(
    z_m: float | np.ndarray,
    focal_px: float = 454.6,
    baseline_m: float = D455_BASELINE_M,
    subpixel_px: float = D455_SUBPIXEL_PX,
) -> float | np.ndarray:
    """Stereo depth RMS error sigma_Z = Z^2 s / (f B) [m] (REFERENCE_NUMBERS.md).

    z_m: range [m]; focal_px: depth focal length [px] (454.6 in the 848-wide mode);
    baseline_m: stereo baseline [m]; subpixel_px: disparity RMS [px].
    About 0.75 cm at 2 m and 3 cm at 4 m in the 848-wide mode.
    """
    z = np.asarray(z_m, dtype=float)
    sigma = z * z * subpixel_px / (focal_px * baseline_m)
    return float(sigma) if sigma.ndim == 0 else sigma


def project_point(p_camera: np.ndarray, intr: CameraIntrinsics) -> tuple[float, float]:
    """Pinhole projection of a camera-frame point (3,) to pixels (u, v); needs z > 0."""
    x, y, z = np.asarray(p_camera, dtype=float)
    if not z > 0:
        raise GeometryError(f"point must lie in front of the camera (z > 0), got z={z}")
    return intr.fx * x / z + intr.cx, intr.fy * y / z + intr.cy


def backproject_pixel(u: float, v: float, z_m: float, intr: CameraIntrinsics) -> np.ndarray:
    """Paper eq. (backprojection): X = (u - cx) Z / fx, Y = (v - cy) Z / fy. Returns p_camera (3,)."""
    _check_uvz(u, v, z_m)
    return np.array([(u - intr.cx) * z_m / intr.fx, (v - intr.cy) * z_m / intr.fy, z_m])


def jacobian_camera_wrt_uvz(u: float, v: float, z_m: float, intr: CameraIntrinsics) -> np.ndarray:
    """d p_camera / d (u, v, Z) (3, 3) of the back-projection."""
    return np.array(
        [
            [z_m / intr.fx, 0.0, (u - intr.cx) / intr.fx],
            [0.0, z_m / intr.fy, (v - intr.cy) / intr.fy],
            [0.0, 0.0, 1.0],
        ]
    )


def measurement_in_frame(
    u: float,
    v: float,
    z_m: float,
    sigma_uvz: tuple[float, float, float],
    intr: CameraIntrinsics,
    T_frame_camera: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Back-project (u, v, Z) into any frame F and propagate its covariance (paper eq. meas_cov).

    sigma_uvz: (sigma_u [px], sigma_v [px], sigma_Z [m]);
    T_frame_camera: (4, 4) rigid transform from the camera to frame F.
    Returns (p_frame (3,), R_frame (3, 3)) with R = J diag(su^2, sv^2, sZ^2) J^T and
    J = R_frame_camera d p_camera / d(u, v, Z), the exact Jacobian of the whole mapping.
    """
    su, sv, sz = (float(s) for s in sigma_uvz)
    if not all(np.isfinite((su, sv, sz))) or min(su, sv, sz) < 0:
        raise GeometryError(f"sigmas must be finite and >= 0, got {sigma_uvz!r}")
    T = np.asarray(T_frame_camera, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise GeometryError(f"T_frame_camera must be a finite (4, 4) transform, got shape {T.shape}")
    p_camera = backproject_pixel(u, v, z_m, intr)
    R_frame_camera = T[:3, :3]
    J = R_frame_camera @ jacobian_camera_wrt_uvz(u, v, z_m, intr)  # (3, 3)
    cov = J @ np.diag([su * su, sv * sv, sz * sz]) @ J.T
    return R_frame_camera @ p_camera + T[:3, 3], 0.5 * (cov + cov.T)


def add_camera_pose_covariance(p_world: np.ndarray, R_world: np.ndarray, p_world_camera: np.ndarray,
                               rotation_sigma_rad: float, position_sigma_m: float) -> np.ndarray:
    """R_world (3, 3) [m^2] of a back-projected point p_world (3,) [m] plus the error of the camera pose it was
    back-projected with: a small rotation dtheta (sigma rotation_sigma_rad per axis [rad]) of the camera about its
    centre p_world_camera (3,) moves the point by dtheta x (p - c), J = -[p - c]x, so the term is
    sigma^2 J J^T = sigma^2 (|r|^2 I - r r^T) across the ray r = p - c; a position error (sigma position_sigma_m
    per axis [m]) moves it by the same vector. The paper's Jacobian covariance with the pose error terms."""
    r = np.asarray(p_world, dtype=float) - np.asarray(p_world_camera, dtype=float)
    s2 = float(rotation_sigma_rad) ** 2
    pose = s2 * (float(r @ r) * np.eye(3) - np.outer(r, r)) + float(position_sigma_m) ** 2 * np.eye(3)
    return np.asarray(R_world, dtype=float) + pose


def measurement_to_world(
    u: float,
    v: float,
    z_m: float,
    sigma_uvz: tuple[float, float, float],
    intr: CameraIntrinsics,
    T_world_camera: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(u, v, Z) to the world (odom) frame: T_world_camera = T_world_base T_base_camera."""
    return measurement_in_frame(u, v, z_m, sigma_uvz, intr, T_world_camera)


def camera_point_to_measurement(
    p_camera: np.ndarray, intr: CameraIntrinsics
) -> tuple[float, float, float]:
    """Inverse of the back-projection: the (u, v, Z) a perfect camera would report for p_camera."""
    u, v = project_point(p_camera, intr)
    return u, v, float(p_camera[2])


@dataclass(frozen=True, kw_only=True)
class CameraMount:
    """Where the head RGB-D camera sits on the robot.

    parent_body: body the camera is rigidly attached to (the G1 has no neck: torso_link).
    p_parent_camera_m: camera optical centre in the parent body frame [m].
    pitch_down_rad: downward tilt of the optical axis from the parent's +x axis [rad].
    The default places a D455 on top of the G1's head looking slightly down the court.
    """

    parent_body: str = "torso_link"
    p_parent_camera_m: tuple[float, float, float] = (0.06, 0.0, 0.45)
    pitch_down_rad: float = 0.15

    def T_parent_camera(self) -> np.ndarray:
        """(4, 4) transform from the optical frame (x right, y down, z forward) to the parent body."""
        # Optical axes expressed in the body frame (x fwd, y left, z up) before the tilt.
        R_body_optical = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
        c, s = np.cos(self.pitch_down_rad), np.sin(self.pitch_down_rad)
        R_pitch = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # +pitch tips +x down
        return make_transform(R_pitch @ R_body_optical, np.asarray(self.p_parent_camera_m, dtype=float))


def _check_uvz(u: float, v: float, z_m: float) -> None:
    if not np.isfinite(u) or not np.isfinite(v):
        raise GeometryError(f"pixel coordinates must be finite, got ({u}, {v})")
    if not np.isfinite(z_m) or z_m <= 0:
        raise GeometryError(f"depth must be finite and positive, got {z_m}")
