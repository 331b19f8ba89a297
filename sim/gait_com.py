"""Centre of mass of the simulated G1's gait (sim/gait.py): a LIPM whose ZMP stays inside the support polygon.

Model: the linear inverted pendulum (Kajita et al. 2001/2003, "Biped walking pattern generation by using preview
control of zero-moment point", ICRA 2003) with omega = sqrt(g / z_com), written in the divergent component of motion
xi = c + c_dot / omega (Englsberger, Ott & Albu-Schaeffer 2015, "Three-dimensional bipedal walking control based on
divergent component of motion", IEEE T-RO 31(2)):

    xi_dot = omega (xi - p),    c_dot = omega (xi - c),    c_ddot = omega^2 (c - p)

Reference: a continuous, piecewise-linear ZMP through the planned footholds: constant at the stance sole's centre in
single support, moving linearly from one sole to the next in double support (Englsberger et al. 2014, "Trajectory
generation for continuous leg forces during double support and heel-to-toe shift based on divergent component of
motion", IROS). For a segment p(t) = a + (b - a) t / tau the DCM that ends at xi_e is

    xi(t) = p(t) + p_dot / omega + exp(omega (t - tau)) (xi_e - b - p_dot / omega),

so the reference DCM follows backwards from the end of the plan (at rest over the middle of the last two soles).

Control: the ZMP applied to the pendulum is the DCM tracking law p = p_ref + (1 + k / omega)(xi - xi_ref)
(Englsberger 2015, Sec. IV; the DCM error decays as exp(-k t)), then clipped into the support polygon shrunk by a
margin: a real foot can only push inside its sole, so the LIPM's ZMP never leaves it, whatever the replanning of the
footholds does to the reference. The pendulum is integrated exactly over each step for the ZMP held constant.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sim.feasibility import project_to_polygon, shrink_polygon


def dcm_segment_start(a: np.ndarray, b: np.ndarray, tau_s: float, xi_end: np.ndarray, omega: float) -> np.ndarray:
    """DCM at the start of a linear ZMP segment a -> b of duration tau_s [s] that ends at xi_end (2,) [m]."""
    if tau_s <= 1e-9:
        return np.asarray(xi_end, dtype=float)
    p_dot = (b - a) / tau_s
    return a + p_dot / omega + math.exp(-omega * tau_s) * (xi_end - b - p_dot / omega)


def dcm_reference(segments: Sequence[tuple[np.ndarray, np.ndarray, float]], xi_end: np.ndarray, omega: float) -> np.ndarray:
    """DCM at the start of the first of consecutive linear ZMP segments (a, b, tau) [m, m, s] ending at xi_end."""
    xi = np.asarray(xi_end, dtype=float)
    for a, b, tau in reversed(segments):
        xi = dcm_segment_start(np.asarray(a, float), np.asarray(b, float), float(tau), xi, omega)
    return xi


def dcm_reference_xy(segments: Sequence[tuple[float, float, float, float, float]], xi_end: tuple[float, float],
                     omega: float) -> tuple[float, float]:  # fmt: skip
    """``dcm_reference`` on floats: segments (ax, ay, bx, by, tau) [m, s], xi_end (x, y) [m]; the same arithmetic."""
    x, y = xi_end
    for ax, ay, bx, by, tau in reversed(segments):
        if tau <= 1e-9:
            continue
        dx, dy = (bx - ax) / tau, (by - ay) / tau
        e = math.exp(-omega * tau)
        x = ax + dx / omega + e * (x - bx - dx / omega)
        y = ay + dy / omega + e * (y - by - dy / omega)
    return x, y


class LipmState:
    """The pendulum's CoM c (2,) and DCM xi (2,) [m], with the last applied ZMP p (2,) [m]."""

    def __init__(self, c_xy: np.ndarray) -> None:
        self.reset(c_xy)

    def reset(self, c_xy: np.ndarray) -> None:
        self.c = np.asarray(c_xy, dtype=float).copy()
        self.xi = self.c.copy()
        self.p = self.c.copy()

    def control(self, p_ref: np.ndarray, xi_ref: np.ndarray, omega: float, gain_per_s: float,
                support_hull: np.ndarray, margin_m: float) -> np.ndarray:  # fmt: skip
        """ZMP (2,) of the DCM tracking law, clipped into the support polygon shrunk by ``margin_m``."""
        if len(support_hull) >= 3:
            support_hull = shrink_polygon(support_hull, margin_m)
        return self.control_in(p_ref, xi_ref, omega, gain_per_s, support_hull)

    def control_in(self, p_ref: np.ndarray, xi_ref: np.ndarray, omega: float, gain_per_s: float,
                   polygon: np.ndarray) -> np.ndarray:  # fmt: skip
        """``control`` with the support polygon already shrunk by the margin (or fewer than 3 points: no clip)."""
        k = 1.0 + gain_per_s / omega
        p = np.array([float(p_ref[0]) + k * (float(self.xi[0]) - float(xi_ref[0])),
                      float(p_ref[1]) + k * (float(self.xi[1]) - float(xi_ref[1]))])  # fmt: skip
        if len(polygon) >= 3:
            p = project_to_polygon(p, polygon)
        return p

    def bound_error(self, xi_ref: np.ndarray, max_error_m: float) -> bool:
        """Keep the DCM within ``max_error_m`` of its reference (moving the CoM with it); True if it had to.

        With the ZMP clipped at the support's edge the DCM diverges exponentially; a walking robot would take a
        recovery step, which this gait's base-driven footsteps do not plan. The bound keeps the pattern finite; the
        jump it makes shows in the whole-body ZMP, and sim/feasibility.py judges it (a fall)."""
        (x0, x1), (r0, r1) = self.xi.tolist(), (float(xi_ref[0]), float(xi_ref[1]))
        e0, e1 = x0 - r0, x1 - r1
        n = math.sqrt(e0 * e0 + e1 * e1)  # np.linalg.norm's arithmetic
        if n <= max_error_m:
            return False
        f = max_error_m / n - 1.0
        (c0, c1) = self.c.tolist()
        self.xi = np.array([x0 + e0 * f, x1 + e1 * f])
        self.c = np.array([c0 + e0 * f, c1 + e1 * f])
        return True

    def advance(self, p: np.ndarray, omega: float, dt_s: float) -> None:
        """Integrate the pendulum exactly over ``dt_s`` [s] with the ZMP held at ``p`` (two floats per axis: this
        runs at every gait step)."""
        p0, p1 = float(p[0]), float(p[1])
        self.p = np.array([p0, p1])
        if dt_s <= 0.0:
            return
        (x0, x1), (c0, c1) = self.xi.tolist(), self.c.tolist()
        w0, w1 = x0 - p0, x1 - p1
        u0, u1 = c0 - p0, c1 - p1
        e = math.exp(omega * dt_s)
        h = 0.5 * (e - 1.0 / e)
        self.xi = np.array([p0 + e * w0, p1 + e * w1])
        self.c = np.array([p0 + u0 / e + w0 * h, p1 + u1 / e + w1 * h])

    def acceleration(self, omega: float) -> np.ndarray:
        """CoM acceleration (2,) [m/s^2]: omega^2 (c - p)."""
        return omega * omega * (self.c - self.p)
