"""Rigid-transform helpers shared by every stage: rotations, quaternions (wxyz) and yaw."""
from __future__ import annotations

import numpy as np

GRAVITY_MPS2 = 9.80665


def rot_z(yaw_rad: float) -> np.ndarray:
    """Rotation matrix about +Z by ``yaw_rad`` [rad]. Shape (3, 3)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def quat_wxyz_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) to rotation matrix (3, 3); the input is normalised first."""
    q = np.asarray(q_wxyz, dtype=float)
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < 1e-12:
        raise ValueError(f"quaternion must be finite and non-zero, got {q!r}")
    w, x, y, z = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) to a unit quaternion (w, x, y, z) with w >= 0 (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def yaw_of_matrix(R: np.ndarray) -> float:
    """Heading [rad] of a rotation matrix: the angle of its x axis projected on the XY plane."""
    return float(np.arctan2(R[1, 0], R[0, 0]))


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return float((angle_rad + np.pi) % (2.0 * np.pi) - np.pi)


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Homogeneous transform (4, 4) from rotation (3, 3) and translation (3,)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of a homogeneous rigid transform (4, 4)."""
    R, t = T[:3, :3], T[:3, 3]
    return make_transform(R.T, -R.T @ t)


def skew(w: np.ndarray) -> np.ndarray:
    """Cross-product matrix (3, 3) of a vector (3,): skew(w) @ v = w x v."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) [rad] of a rotation matrix (3, 3): axis times angle, angle in [0, pi].

    Taken from the unit quaternion (w >= 0), which stays well conditioned at 0 and near pi."""
    q = matrix_to_quat_wxyz(R)
    v = q[1:]
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        return 2.0 * v  # first order: angle ~ 2 |v| about v
    return (2.0 * float(np.arctan2(s, q[0])) / s) * v


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a rotation vector (3,) [rad] (Rodrigues)."""
    w = np.asarray(w, dtype=float)
    theta = float(np.linalg.norm(w))
    W = skew(w)
    if theta < 1e-8:
        return np.eye(3) + W + 0.5 * W @ W
    return np.eye(3) + (np.sin(theta) / theta) * W + ((1.0 - np.cos(theta)) / theta**2) * W @ W


def _so3_left_jacobian(w: np.ndarray) -> np.ndarray:
    """V(w) = I + (1 - cos t) / t^2 W + (t - sin t) / t^3 W^2: maps a twist's linear part to the translation."""
    theta = float(np.linalg.norm(w))
    W = skew(w)
    if theta < 1e-6:
        return np.eye(3) + 0.5 * W + W @ W / 6.0
    return np.eye(3) + ((1.0 - np.cos(theta)) / theta**2) * W + ((theta - np.sin(theta)) / theta**3) * W @ W


def se3_log(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Twist (v (3,) [m], w (3,) [rad]) with se3_exp(v, w) = T for a rigid transform (4, 4)."""
    T = np.asarray(T, dtype=float)
    w = so3_log(T[:3, :3])
    v = np.linalg.solve(_so3_left_jacobian(w), T[:3, 3])
    return v, w


def se3_exp(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Rigid transform (4, 4) of the twist (v (3,) [m], w (3,) [rad]) applied for unit time."""
    w = np.asarray(w, dtype=float)
    return make_transform(so3_exp(w), _so3_left_jacobian(w) @ np.asarray(v, dtype=float))


def interpolate_pose(T_a: np.ndarray, T_b: np.ndarray, s: float) -> np.ndarray:
    """Pose (4, 4) a fraction s (clipped to [0, 1]) along the SE(3) geodesic from T_a to T_b:
    T_a exp(s log(T_a^-1 T_b)), a constant screw motion (rotation about and translation along one axis)."""
    s = min(max(float(s), 0.0), 1.0)
    T_a = np.asarray(T_a, dtype=float)
    v, w = se3_log(invert_transform(T_a) @ np.asarray(T_b, dtype=float))
    return T_a @ se3_exp(s * v, s * w)
