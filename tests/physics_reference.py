"""Independent reference physics for tests: fine RK4 of the drag model with an event-located bounce.

Written separately from pipeline.estimation so the estimator is checked against physics it did
not compute itself.
"""
from __future__ import annotations

import numpy as np


def drag_derivative(state: np.ndarray, g: float, k1: float, k2: float) -> np.ndarray:
    v = state[3:]
    a = np.array([0.0, 0.0, -g]) - k1 * v - k2 * np.linalg.norm(v) * v
    return np.concatenate([v, a])


def rk4_trajectory(
    x0: np.ndarray,
    duration_s: float,
    g: float = 9.80665,
    k1: float = 0.0,
    k2: float = 0.0186,
    h: float = 1e-4,
    bounce: tuple[float, float, float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate with RK4 at step h; bounce = (z_b, e, mu, grip) applies the ground reset.

    Returns times (N,) and states (N, 6).
    """
    n = int(round(duration_s / h))
    xs = np.empty((n + 1, 6))
    xs[0] = x0
    x = np.array(x0, dtype=float)
    for i in range(n):
        k_1 = drag_derivative(x, g, k1, k2)
        k_2 = drag_derivative(x + 0.5 * h * k_1, g, k1, k2)
        k_3 = drag_derivative(x + 0.5 * h * k_2, g, k1, k2)
        k_4 = drag_derivative(x + h * k_3, g, k1, k2)
        x_new = x + h / 6.0 * (k_1 + 2 * k_2 + 2 * k_3 + k_4)
        if bounce is not None and x_new[2] < bounce[0] and x_new[5] < 0:
            zb, e, mu, grip = bounce
            # Linear interpolation of the contact instant inside this tiny step.
            frac = (x[2] - zb) / (x[2] - x_new[2])
            xc = x + frac * (x_new - x)
            vt = np.hypot(xc[3], xc[4])
            scale = max(vt - mu * (1 + e) * abs(xc[5]), grip * vt) / vt if vt > 1e-9 else 1.0
            xc[3:5] *= scale
            xc[5] = -e * xc[5]
            xc[2] = zb
            rest = (1 - frac) * h
            x_new = xc + rest * drag_derivative(xc, g, k1, k2)
        x = x_new
        xs[i + 1] = x
    return np.arange(n + 1) * h, xs
