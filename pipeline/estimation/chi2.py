"""Chi-square distribution for the Mahalanobis gate (paper IV-C): CDF and quantile in pure Python.

The gate needs one quantile per confidence; scipy.stats would do it, but importing it costs 1.5-2 s, and the
import happened lazily at the first measurement of the first ball, stalling the perception loop that long.
The CDF of a chi-square with k degrees of freedom is the regularized lower incomplete gamma P(k/2, x/2),
evaluated by its series below a + 1 and by Lentz's continued fraction for Q above (Numerical Recipes, 6.2);
the quantile is the bisection of that monotone CDF to double precision.
"""
from __future__ import annotations

import math

_EPS = 1e-15
_MAX_TERMS = 1000


def _lower_gamma_series(a: float, x: float) -> float:
    """P(a, x) by its power series, for x < a + 1."""
    term = total = 1.0 / a
    n = a
    for _ in range(_MAX_TERMS):
        n += 1.0
        term *= x / n
        total += term
        if abs(term) < abs(total) * _EPS:
            break
    return total * math.exp(-x + a * math.log(x) - math.lgamma(a))


def _upper_gamma_fraction(a: float, x: float) -> float:
    """Q(a, x) = 1 - P(a, x) by the continued fraction (modified Lentz), for x >= a + 1."""
    tiny = 1e-300
    b = x + 1.0 - a
    c = 1.0 / tiny
    d = 1.0 / b
    h = d
    for i in range(1, _MAX_TERMS):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < _EPS:
            break
    return h * math.exp(-x + a * math.log(x) - math.lgamma(a))


def chi2_cdf(x: float, dof: int) -> float:
    """P(X <= x) for X chi-square with `dof` >= 1 degrees of freedom; x [-] (0 below zero)."""
    if dof < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {dof}")
    if x <= 0.0:
        return 0.0
    a, half = 0.5 * dof, 0.5 * x
    if half < a + 1.0:
        return _lower_gamma_series(a, half)
    return 1.0 - _upper_gamma_fraction(a, half)


def chi2_ppf(confidence: float, dof: int) -> float:
    """The quantile tau with P(X <= tau) = confidence, for confidence in (0, 1) and dof >= 1."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    lo, hi = 0.0, max(1.0, float(dof))
    while chi2_cdf(hi, dof) < confidence:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if chi2_cdf(mid, dof) < confidence:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-13 * hi:
            break
    return 0.5 * (lo + hi)
