"""Ground bounce of a spinning ball and the spread of its outcome over the courts the robot may play on.

Bounce map (a rigid-body frictional impact of a hollow ball on a rigid floor, per unit mass):
the contact point slips at s = v_xy + w x (-r z) = (v_x - r w_y, v_y + r w_x); the floor's normal
impulse is (1 + e) |v_z-| and its tangential impulse J opposes s with magnitude
min(mu (1 + e) |v_z-|, (1 - grip) |s|): the ball slides all through the impact, or it stops
slipping (rolls) first. J changes v_xy by J and the spin by I dw = (-r z) x (m J).
grip = 1 / (1 + I / (m r^2)) is the horizontal speed kept by a spinless ball that ends up rolling:
for a thin shell (I = 2/3 m r^2) it is 0.6, BallModel.grip_ratio. Without spin this is exactly the paper's
slide-or-grip map (dynamics.bounce_velocity). References: R. Cross, "Grip-slip behavior of a
bouncing ball", Am. J. Phys. 70 (2002); H. Brody, "That's how the ball bounces", Phys. Teach. 1984.

Court spread: restitution and sliding friction differ between courts (hard, clay, grass) and
between balls: e 0.73-0.81 for a ball within ITF limits, sliding friction about 0.4-0.9 (issue #17,
the default CourtSpread); a wider spread (e 0.70-0.82, mu 0-0.9, the issue's benchmark) is a
parameter. The filter does not know them, so the
post-bounce covariance gets the outcome's spread over a grid of (e, mu) court hypotheses, along
exactly the directions those parameters move the state (court_spread_covariance).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.estimation.dynamics import FLIGHT_DIM, BallModel


@dataclass(frozen=True, kw_only=True)
class CourtSpread:
    """The courts a bounce may happen on, as ranges the filter's bounce covariance must cover.

    Defaults: real courts (ITF ball restitution 0.73-0.81, sliding friction 0.4-0.9, issue #17).
    WIDE_COURT_SPREAD adds the frictionless extreme and more restitution spread.

    restitution_range: (min, max) vertical coefficient of restitution e [-], inside (0, 1)
    friction_range: (min, max) sliding friction mu ball-court [-], >= 0
    restitution_points / friction_points: grid hypotheses per range (>= 2); the covariance is the
        mean outer product of the outcomes' deviations from the nominal court's outcome [-]
    """

    restitution_range: tuple[float, float] = (0.73, 0.81)
    friction_range: tuple[float, float] = (0.4, 0.9)
    restitution_points: int = 3
    friction_points: int = 4

    def __post_init__(self) -> None:
        e_lo, e_hi = self.restitution_range
        mu_lo, mu_hi = self.friction_range
        if not 0.0 < e_lo <= e_hi < 1.0:
            raise ValueError(f"restitution_range must satisfy 0 < min <= max < 1, got {self.restitution_range}")
        if not 0.0 <= mu_lo <= mu_hi:
            raise ValueError(f"friction_range must satisfy 0 <= min <= max, got {self.friction_range}")
        if self.restitution_points < 2 or self.friction_points < 2:
            raise ValueError(f"need >= 2 grid points per range, got {self.restitution_points}, {self.friction_points}")

    def hypotheses(self) -> list[tuple[float, float]]:
        """(e, mu) grid over the spread: the mid-quantiles of uniform distributions on the ranges.

        Points at (i + 1/2) / k of each range give the uniform's variance (range^2 / 12) to within 10 %.
        """
        def mid_quantiles(lo: float, hi: float, k: int) -> np.ndarray:
            return lo + (hi - lo) * (np.arange(k) + 0.5) / k

        es = mid_quantiles(*self.restitution_range, self.restitution_points)
        mus = mid_quantiles(*self.friction_range, self.friction_points)
        return [(float(e), float(mu)) for e in es for mu in mus]


WIDE_COURT_SPREAD = CourtSpread(restitution_range=(0.70, 0.82), friction_range=(0.0, 0.9))


def bounce_state(
    x_world: np.ndarray, model: BallModel, restitution: float | None = None, friction: float | None = None
) -> np.ndarray:
    """State just after a ground contact, from the state (6,) or (9,) at the contact; position unchanged.

    restitution / friction override the model's nominal court (a court hypothesis). A (6,) state
    is a ball without spin and keeps no spin after the bounce (the paper's model).
    """
    x = np.array(x_world, dtype=float)
    e = model.restitution if restitution is None else restitution
    mu = model.bounce_friction if friction is None else friction
    grip = model.grip_ratio
    r = model.radius_m
    vx, vy, vz = x[3], x[4], x[5]
    spinning = x.shape[0] > FLIGHT_DIM
    wx, wy = (x[6], x[7]) if spinning else (0.0, 0.0)
    sx, sy = vx - r * wy, vy + r * wx  # contact-point slip velocity
    s = math.hypot(sx, sy)
    if s > 1e-9:
        j = min(mu * (1.0 + e) * abs(vz), (1.0 - grip) * s)  # slide, or stop slipping (roll)
        jx, jy = -j * sx / s, -j * sy / s
        x[3] = vx + jx
        x[4] = vy + jy
        if spinning and grip < 1.0:
            # I dw = (-r z) x (m J)  ->  dw = (m r^2 / I) / r * (J_y, -J_x, 0), m r^2 / I = grip / (1 - grip)
            k = grip / ((1.0 - grip) * r)
            x[6] = wx + k * jy
            x[7] = wy - k * jx
    x[5] = -e * vz
    return x


def bounce_state_jacobian(x_world: np.ndarray, model: BallModel, eps: float = 1e-6) -> np.ndarray:
    """d bounce_state / d x (n, n) by central differences (a bounce happens once per track)."""
    x = np.asarray(x_world, dtype=float)
    n = x.shape[0]
    J = np.eye(n)
    for i in range(3, n):
        d = np.zeros(n)
        d[i] = eps
        J[:, i] = (bounce_state(x + d, model) - bounce_state(x - d, model)) / (2.0 * eps)
    return J


def court_spread_covariance(x_contact: np.ndarray, model: BallModel, spread: CourtSpread) -> np.ndarray:
    """Covariance (n, n) of the post-bounce state over the court hypotheses, about the nominal outcome.

    It lies along the directions e and mu move the state (v_z with e; v_xy and the spin with mu),
    and it grows with the impact speed, so a hard, steep bounce gets the large horizontal
    uncertainty a court mismatch really produces (metres per second) and a grazing one does not.
    """
    x = np.asarray(x_contact, dtype=float)
    nominal = bounce_state(x, model)
    hyps = spread.hypotheses()
    D = np.array([bounce_state(x, model, e, mu) - nominal for e, mu in hyps])  # (k, n)
    return D.T @ D / len(hyps)
