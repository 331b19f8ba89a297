"""Contact candidates on a band of hitting heights, from one rollout (an adaptive designation of z0).

The paper intercepts the predicted trajectory on "a designated hitting height" z0. One fixed
plane misses every ball whose post-bounce apex stays below it, and for the others it fixes
the contact point, hence the base move, whatever time the robot has. This module designates
the hitting height per ball instead: it intersects the rollout with a set of horizontal planes
z_k (a band around the nominal z0) and returns every crossing as a candidate; the interception
planner then picks the candidate the robot can reach with the largest margin.

Between two rollout samples the flight is a parabola to second order: with the sample state
(p_i, v_i) and the mean acceleration a = (v_{i+1} - v_i) / dt of the step, the crossing of z_k
is the root in [0, dt] of z_i + v_z,i tau + a_z tau^2 / 2 = z_k, and p, v at the root follow
from the same polynomial. Steps that contain a bounce are skipped (the ball is then near the
ground, far below any hitting height). Pure numpy, no state.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ContactCandidate:
    """A crossing of the hitting height ``height_m``: absolute time [s], ball position and velocity (3,) world frame.

    Field names match pipeline.estimation.prediction.Crossing, so it goes wherever a Crossing does.
    """

    t_s: float
    p_world: np.ndarray
    v_world: np.ndarray
    after_bounce: bool
    descending: bool
    height_m: float


def contact_candidates(
    times_s: np.ndarray,
    p_world: np.ndarray,
    v_world: np.ndarray,
    bounce_times_s: Sequence[float],
    heights_m: Sequence[float],
) -> tuple[ContactCandidate, ...]:
    """Every crossing of every height in ``heights_m`` along rollout samples (N,), (N, 3), (N, 3), in time order."""
    t = np.asarray(times_s, dtype=float)
    P = np.asarray(p_world, dtype=float)
    V = np.asarray(v_world, dtype=float)
    if len(t) < 2:
        return ()
    dt = np.diff(t)  # (n,)
    A = np.diff(V, axis=0) / np.where(dt > 0.0, dt, np.inf)[:, None]  # (n, 3) mean acceleration of each step
    t0 = t[:-1]
    bounces = np.sort(np.asarray(list(bounce_times_s), dtype=float))
    # Steps holding a bounce are skipped; a step is after the bounce when one happened at or before its start.
    n_before_end = np.searchsorted(bounces, t[1:], side="right")
    n_before_start = np.searchsorted(bounces, t0, side="right")
    usable = (dt > 0.0) & (n_before_end == n_before_start)
    z = np.asarray([float(h) for h in heights_m])[:, None]  # (H, 1)
    c1, c2 = V[:-1, 2][None, :], 0.5 * A[:, 2][None, :]  # (1, n)
    c0 = P[:-1, 2][None, :] - z  # (H, n)
    disc = c1 * c1 - 4.0 * c2 * c0
    ok = usable[None, :] & (disc >= 0.0)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    q = -0.5 * (c1 + np.copysign(sq, c1))
    with np.errstate(divide="ignore", invalid="ignore"):
        linear = np.abs(c2) < 1e-12
        r1 = np.where(linear, -c0 / np.where(np.abs(c1) > 1e-12, c1, np.nan), q / c2)
        r2 = np.where(linear, np.nan, c0 / q)
    roots = np.stack([r1, r2])  # (2, H, n)
    # [0, dt): a root exactly at a sample belongs to the step that starts there.
    hit = ok[None] & np.isfinite(roots) & (roots >= 0.0) & (roots < dt[None, None, :])
    _, k, i = np.nonzero(hit)
    tau = roots[hit]
    found = sorted(zip((t0[i] + tau).tolist(), i.tolist(), tau.tolist(), z[k, 0].tolist()))
    out = []
    for t_c, i, tau, z in found:
        p = P[i] + V[i] * tau + 0.5 * A[i] * tau * tau
        v = V[i] + A[i] * tau
        p[2] = z
        out.append(ContactCandidate(t_c, p, v, bool(n_before_start[i] > 0), bool(v[2] < 0.0), z))
    return tuple(out)
