"""The gate's chi-square quantile against closed forms: 2 dof is exponential, 1 dof is a squared normal, and
3 dof has the CDF erf(sqrt(x/2)) - sqrt(2x/pi) exp(-x/2)."""
from __future__ import annotations

import math
import statistics

import pytest

from pipeline.estimation.chi2 import chi2_cdf, chi2_ppf
from pipeline.estimation.ekf import chi2_gate_threshold

CONFIDENCES = (0.05, 0.5, 0.9, 0.95, 0.99, 0.997, 0.9999)


@pytest.mark.parametrize("p", CONFIDENCES)
def test_two_dof_is_the_exponential_quantile(p):
    assert chi2_ppf(p, 2) == pytest.approx(-2.0 * math.log(1.0 - p), rel=1e-10)


@pytest.mark.parametrize("p", CONFIDENCES)
def test_one_dof_is_the_squared_two_sided_normal_quantile(p):
    z = statistics.NormalDist().inv_cdf(0.5 + 0.5 * p)
    assert chi2_ppf(p, 1) == pytest.approx(z * z, rel=1e-9)


@pytest.mark.parametrize("x", (0.01, 0.5, 2.0, 3.0, 7.81, 14.16, 40.0))
def test_three_dof_cdf_matches_its_closed_form(x):
    closed = math.erf(math.sqrt(x / 2.0)) - math.sqrt(2.0 * x / math.pi) * math.exp(-x / 2.0)
    assert chi2_cdf(x, 3) == pytest.approx(closed, rel=1e-10, abs=1e-14)


def test_the_textbook_gate_values_for_three_dof():
    assert chi2_gate_threshold(0.95, 3) == pytest.approx(7.8147, abs=1e-4)
    assert chi2_gate_threshold(0.99, 3) == pytest.approx(11.3449, abs=1e-4)
    assert chi2_ppf(0.5, 6) == pytest.approx(5.3481, abs=1e-4)  # the median of 6 dof, a table value


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="confidence"):
        chi2_ppf(1.0, 3)
    with pytest.raises(ValueError, match="degrees of freedom"):
        chi2_cdf(1.0, 0)
