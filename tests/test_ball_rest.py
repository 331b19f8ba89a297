"""A ball at rest on the court stays at rest without bouncing; a dropped ball still bounces."""
from __future__ import annotations

import math

import numpy as np

from sim.world import SimWorld


def test_a_parked_ball_rests_on_the_court_with_no_floor_contacts():
    world = SimWorld()
    r = world.config.ball.radius_m
    p0 = world.data.qpos[world._ball_qadr : world._ball_qadr + 3].copy()
    contacts = []
    for _ in range(200):
        contacts += world.step(10)  # 2 s
    p = world.data.qpos[world._ball_qadr : world._ball_qadr + 3]
    assert not [c for c in contacts if c.geom == world.floor_geom]
    assert abs(p[2] - r) < 1e-9 and np.allclose(p[:2], p0[:2], atol=1e-9)
    assert np.allclose(world.data.qvel[world._ball_dadr : world._ball_dadr + 3], 0.0, atol=0.02)


def test_a_dropped_ball_still_bounces():
    """From 1 m a ball hits the court at about sqrt(2 g h) = 4.4 m/s (drag takes a few per cent) and rebounds."""
    world = SimWorld()
    world.set_ball(np.array([3.0, 2.0, 1.0]), np.zeros(3))
    bounces, vz_max_after = [], -math.inf
    for _ in range(1200):
        contacts = world.step(1)
        bounces += [c for c in contacts if c.geom == world.floor_geom]
        if bounces:
            vz_max_after = max(vz_max_after, float(world.data.qvel[world._ball_dadr + 2]))
    assert len(bounces) >= 1
    assert 2.5 < vz_max_after < 4.4  # restitution 0.7-0.8 of the 4.2-4.4 m/s impact
