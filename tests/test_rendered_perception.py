import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from sim.rendered_perception import RenderedPerception, ball_image_motion  # noqa: E402
from sim.world import SimWorld  # noqa: E402

CHI2_3DOF_997 = 13.93  # 99.7 % quantile of the chi-square distribution with 3 dof


@pytest.fixture(scope="module")
def rig():
    world = SimWorld()
    perception = RenderedPerception(world, seed=5)
    yield world, perception
    perception.close()


def _fly(world, perception, p0, v0, ticks, steps_per_tick=10):
    world.reset()
    perception.reset()
    world.set_ball(np.array(p0, float), np.array(v0, float))
    mujoco.mj_forward(world.model, world.data)
    truth, out = {}, []
    for _ in range(ticks):
        t = world.t_s
        truth[round(t, 6)] = world.ball_state()[0]
        m = perception.measure(t)
        if m is not None:
            out.append((t, m))
        world.step(steps_per_tick)
    return truth, out


def test_measurements_of_a_ball_in_flight_are_near_the_truth(rig):
    world, perception = rig
    truth, out = _fly(world, perception, (8.0, 0.3, 1.3), (-13.0, -0.2, 1.5), ticks=40)
    latency = perception.config.camera.latency_s
    assert len(out) >= 0.85 * (40 - round(latency * 100))  # almost every frame, once the latency has passed
    d2, err = [], []
    for t_now, (t_cap, p, R) in out:
        assert t_now - t_cap >= latency - 1e-9  # delivered no earlier than capture + latency
        e = p - truth[round(t_cap, 6)]  # against the true ball at the capture time
        d2.append(float(e @ np.linalg.solve(R, e)))
        err.append(np.linalg.norm(e))
    assert np.mean(np.array(d2) <= CHI2_3DOF_997) >= 0.9  # within 3 sigma (in 3D)
    assert np.median(err) < 0.05  # a few cm at 3-8 m


def test_no_measurement_when_the_ball_is_outside_the_field_of_view(rig):
    world, perception = rig
    _, behind = _fly(world, perception, (-3.0, 0.0, 1.2), (-1.0, 0.0, 0.0), ticks=12)  # behind the robot
    _, aside = _fly(world, perception, (0.5, 6.0, 1.2), (0.0, 1.0, 0.0), ticks=12)  # far to its left
    assert behind == [] and aside == []
    assert perception.frames >= 24 and perception.last_result is not None and perception.last_result.accepted == []


def test_ball_image_motion_matches_finite_differences():
    p, v, f = np.array([0.4, -0.2, 6.0]), np.array([3.0, 1.0, -15.0]), 227.0
    du, dv = ball_image_motion(p, v, f, f)
    dt = 1e-6
    uv = lambda q: f * q[:2] / q[2]  # noqa: E731
    np.testing.assert_allclose((uv(p + v * dt) - uv(p)) / dt, (du, dv), rtol=1e-4)
