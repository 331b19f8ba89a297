"""Tests for pipeline.planning.contacts: hitting-height candidates against closed-form ballistics."""
import math

import numpy as np
import pytest

from pipeline.frames import GRAVITY_MPS2
from pipeline.planning.contacts import contact_candidates

G = GRAVITY_MPS2


def _parabola(p0, v0, t0=0.0, dt=0.01, n=120):
    """Drag-free samples: exactly quadratic, so the per-step parabola is exact."""
    t = t0 + dt * np.arange(n + 1)
    tau = (t - t0)[:, None]
    a = np.array([0.0, 0.0, -G])
    return t, np.asarray(p0) + np.asarray(v0) * tau + 0.5 * a * tau**2, np.asarray(v0) + a * tau


def test_crossings_match_the_closed_form_roots_on_every_height():
    p0, v0 = np.array([6.0, 0.3, 0.05]), np.array([-12.0, -0.5, 5.0])
    t, P, V = _parabola(p0, v0)
    heights = (0.6, 0.95, 1.2)
    cands = contact_candidates(t, P, V, (), heights)
    assert [c.t_s for c in cands] == sorted(c.t_s for c in cands)
    assert len(cands) == 2 * len(heights)  # apex 0.05 + 25 / 2g = 1.32 m: up and down through each plane
    for c in cands:
        # z(t) = z0 + vz t - g t^2 / 2 = h
        disc = v0[2] ** 2 - 2 * G * (c.height_m - p0[2])
        roots = [(v0[2] - math.sqrt(disc)) / G, (v0[2] + math.sqrt(disc)) / G]
        tau = min(roots, key=lambda r: abs(r - c.t_s))
        assert c.t_s == pytest.approx(tau, abs=1e-9)
        np.testing.assert_allclose(c.p_world, p0 + v0 * tau + 0.5 * np.array([0, 0, -G]) * tau**2, atol=1e-9)
        np.testing.assert_allclose(c.v_world, v0 + np.array([0, 0, -G]) * tau, atol=1e-9)
        assert c.descending == (c.v_world[2] < 0.0) and not c.after_bounce


def test_apex_below_a_plane_gives_no_crossing_of_it_but_of_the_lower_ones():
    p0, v0 = np.array([4.0, 0.0, 0.05]), np.array([-12.0, 0.0, 4.0])  # apex 0.05 + 16 / 2g = 0.87 m
    t, P, V = _parabola(p0, v0)
    heights = {round(c.height_m, 3) for c in contact_candidates(t, P, V, (), (0.75, 0.95))}
    assert heights == {0.75}


def test_steps_with_a_bounce_are_skipped_and_later_crossings_are_after_the_bounce():
    # Descend through 0.5 m, bounce at t_b (a new parabola), rise through 0.5 m again.
    t1, P1, V1 = _parabola([8.0, 0.0, 1.0], [-15.0, 0.0, 0.0], n=40)  # z = 1 - g t^2 / 2, ground near t = 0.44
    t_b = math.sqrt(2.0 / G) - 0.003
    keep = t1 < t_b
    z_b = 1.0 - 0.5 * G * t_b**2
    t2, P2, V2 = _parabola([8.0 - 15.0 * t_b, 0.0, z_b], [-12.0, 0.0, 0.75 * G * t_b], t0=t_b + 0.004, n=60)
    t = np.concatenate([t1[keep], t2])
    P = np.concatenate([P1[keep], P2])
    V = np.concatenate([V1[keep], V2])
    cands = contact_candidates(t, P, V, (t_b,), (0.5,))
    assert [c.after_bounce for c in cands] == [False, True, True]
    assert cands[0].descending and not cands[1].descending and cands[2].descending
    assert all(c.t_s < t_b for c in cands[:1]) and all(c.t_s > t_b for c in cands[1:])
