"""Time scalings of the stroke: rest-to-rest minimum jerk and the cubic ease-in / ease-out with a set end slope.

Each maps a normalised time tau in [0, 1] (clipped) to a normalised progress s in [0, 1].
"""
from __future__ import annotations


def minimum_jerk(tau: float) -> float:
    """10 t^3 - 15 t^4 + 6 t^5: rest-to-rest time scaling on [0, 1]."""
    t = min(max(tau, 0.0), 1.0)
    return t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)


def ease_in(tau: float, slope: float) -> float:
    """Cubic on [0, 1] with s(0) = 0, s'(0) = 0, s(1) = 1, s'(1) = slope (slope 2 gives tau^2)."""
    t = min(max(tau, 0.0), 1.0)
    return (3.0 - slope) * t * t + (slope - 2.0) * t * t * t


def ease_out(tau: float, slope: float) -> float:
    """Cubic on [0, 1] with s(0) = 0, s'(0) = slope, s(1) = 1, s'(1) = 0."""
    return 1.0 - ease_in(1.0 - tau, slope)


def phase_fraction(t: float, t0: float, t1: float) -> float:
    """Fraction of [t0, t1] elapsed at t, clipped to [0, 1] (1 for an empty interval)."""
    return 1.0 if t1 <= t0 else min(max((t - t0) / (t1 - t0), 0.0), 1.0)
