"""The simulated gait's footsteps reach the snapshot, the API and the scene: stance soles on the ground under the
robot, none for an executor without stepping legs."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cyboracket_console.runtime import commands as C
from cyboracket_console.runtime.backends import SimBackend, SimBackendConfig
from cyboracket_console.runtime.loops import Runtime

LEG_REACH_M = 0.66  # the G1's hip-to-ankle length with a straight knee (Unitree: thigh 0.33 m, shank 0.33 m)


def _walked(executor: str):
    backend = SimBackend(SimBackendConfig(perception="truth", executor=executor, seed=1))
    with Runtime(backend, realtime=False) as rt:
        rt.submit(C.Start())
        rt.submit(C.Launch(preset="standard", count=1))
        rt.run_for(1.6)  # the robot moves towards the ball's contact
        return rt.snapshot()


def test_stance_feet_are_on_the_ground_under_the_pelvis():
    snap = _walked("sonic")
    robot = snap.robot
    assert robot.feet_planted, "a standing or walking G1 has at least one stance foot"
    p_pelvis = robot.T_world_pelvis[:3, 3]
    for side, p, yaw in robot.feet_planted:
        assert side in ("left", "right") and math.isfinite(yaw)
        assert 0.0 < p[2] < 0.1  # the ankle-roll origin sits 0.035 m above a flat sole
        assert np.linalg.norm(np.asarray(p) - p_pelvis) < LEG_REACH_M + 0.1
    sides = [side for side, _, _ in robot.feet_planted]
    assert len(sides) == len(set(sides))
    from cyboracket_console.api.serialize import snapshot_to_state

    api = snapshot_to_state(snap)["robot"]
    assert len(api["feet_planted"]) == len(robot.feet_planted) and api["feet_planted"][0]["side"] in ("left", "right")


def test_an_executor_without_stepping_legs_has_no_footsteps():
    robot = _walked("ideal").robot
    assert robot.feet_planted == () and robot.feet_planned == ()


def test_the_drawn_sole_is_the_g1_sole():
    """One source for the sole: the outline the scene draws spans the simulator's contact spheres."""
    from cyboracket_console.viser_app.scene import _sole_outline
    from sim.feasibility import FootGeometry

    foot = FootGeometry()
    yaw = 0.7
    segs = _sole_outline(np.array([1.0, 2.0, 0.035]), yaw, 1)
    corners = segs[:, 0, :]
    local = (corners[:, :2] - [1.0, 2.0]) @ np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    assert local[:, 0].min() == pytest.approx(foot.heel_x_m, abs=1e-6)
    assert local[:, 0].max() == pytest.approx(foot.toe_x_m, abs=1e-6)
    assert np.abs(local[:, 1]).max() == pytest.approx(max(foot.heel_half_width_m, foot.toe_half_width_m), abs=1e-6)
    assert np.all(corners[:, 2] < 0.01)  # on the floor, not at the ankle's height
