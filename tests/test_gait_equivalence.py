"""The executors reproduce the trajectories recorded before their speed work (tests/data/gait_equivalence_reference.npz,
written by tests/data/make_gait_equivalence_reference.py from the commit stored in the file).

An 8 s command sequence (stand, walk, walk sideways while turning, run, stop, arm sweeps, a violent swing) runs through
each executor; every 10 ms the pelvis pose, the 29 joints, and for the sonic executor the fall latch, the fall monitor's
ZMP distance, the stance and the step count must match the reference.

Tolerances: 1e-6 m / rad on poses and joints. The faster code computes the same quantities with the same operations,
but some sums are taken in another order (a 12-joint leg model instead of the 29-joint one, scalar instead of BLAS
dot products), which changes the last bit of a double now and then; the gait's pendulum and the arms' PD loops carry
such differences forward without growing them much. The ZMP distance divides finite-difference positions by
(2 ms)^2, so a 1e-12 m difference in a position shows as about 1e-7 m there: its tolerance is 1e-4 m. Discrete
outcomes (the fall latch, the stance, the steps taken) must be identical.
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

_DATA = Path(__file__).parent / "data"
_spec = importlib.util.spec_from_file_location("make_gait_equivalence_reference", _DATA / "make_gait_equivalence_reference.py")
reference_script = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(reference_script)

POSE_TOLERANCE = 1e-6  # [m] and [rad]
ZMP_TOLERANCE_M = 1e-4


@pytest.fixture(scope="module")
def reference():
    return dict(np.load(reference_script.REFERENCE_PATH))


def _pelvis_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Largest position [m] and orientation [rad] difference of free-joint poses (n, 7), quaternions wxyz."""
    dp = float(np.max(np.abs(a[:, :3] - b[:, :3])))
    dots = np.clip(np.abs(np.sum(a[:, 3:] * b[:, 3:], axis=1)), 0.0, 1.0)
    return dp, float(np.max(2.0 * np.arccos(dots)))


@pytest.mark.parametrize("kind", ["sonic", "ideal"])
def test_the_executor_reproduces_the_recorded_reference(reference, kind):
    got = reference_script.run(kind, float(reference["duration_s"]))
    ref = {k.removeprefix(f"{kind}_"): v for k, v in reference.items() if k.startswith(f"{kind}_")}
    assert got["t_s"].shape == ref["t_s"].shape
    np.testing.assert_allclose(got["t_s"], ref["t_s"], rtol=0, atol=1e-12)
    dp, dr = _pelvis_error(got["base_qpos"], ref["base_qpos"])
    assert dp < POSE_TOLERANCE, f"pelvis position differs by {dp:.2e} m from the reference (commit {reference['commit']})"
    assert dr < POSE_TOLERANCE, f"pelvis orientation differs by {dr:.2e} rad from the reference"
    dq = np.abs(got["joint_q"] - ref["joint_q"])
    worst = np.unravel_index(int(np.argmax(dq)), dq.shape)
    assert dq.max() < POSE_TOLERANCE, f"joint {worst[1]} differs by {dq.max():.2e} rad at t = {ref['t_s'][worst[0]]:.2f} s"
    if kind == "sonic":
        np.testing.assert_array_equal(got["fell"], ref["fell"])
        np.testing.assert_array_equal(got["stance"], ref["stance"])
        np.testing.assert_array_equal(got["step_count"], ref["step_count"])
        np.testing.assert_allclose(got["zmp_distance_m"], ref["zmp_distance_m"], rtol=0, atol=ZMP_TOLERANCE_M)


def test_the_reference_exercises_walking_turning_and_a_fall(reference):
    """The sequence is worth comparing: the robot steps, turns, stands and the fall monitor fires."""
    q = reference["sonic_base_qpos"]
    assert reference["sonic_step_count"][-1] >= 10
    assert np.ptp(q[:, 0]) > 1.0 and np.ptp(q[:, 1]) > 0.5  # walked forward and sideways
    yaw = 2.0 * np.arctan2(q[:, 6], q[:, 3])  # heading of a (nearly) upright pelvis
    assert np.ptp(yaw) > 0.5
    assert reference["sonic_fell"].any() and not reference["sonic_fell"][0]
    assert set(np.unique(reference["sonic_stance"])) == {0, 1, 2}
