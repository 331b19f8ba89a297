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


@pytest.fixture(scope="module")
def sim_kin():
    from sim.sonic_kinematics import SimG1Kinematics
    from sim.world import SimWorld

    world = SimWorld()
    return SimG1Kinematics(world.info.g1_path, tuple(world.joint_names))


def test_the_leg_model_gives_the_full_models_ankle_poses(sim_kin):
    """The ankles' pelvis-frame poses depend on the 12 leg joints alone: the leg IK's reduced model (waist, arms and
    base locked) must give the full model's poses, whatever the waist and arms do."""
    import pinocchio as pin

    from sim.gait_legs import LEG_JOINT_NAMES, LegIk

    ik = LegIk(sim_kin)
    rng = np.random.default_rng(3)
    lo, hi = sim_kin.q_lower, sim_kin.q_upper
    legs = [sim_kin.joint_index(n) for n in LEG_JOINT_NAMES]
    for _ in range(20):
        q = rng.uniform(lo, hi)  # all 29 joints anywhere in their ranges
        full = sim_kin.forward(q, frames=("left_ankle_roll_link", "right_ankle_roll_link"))
        pin.forwardKinematics(ik.leg_model, ik.leg_data, q[legs])
        for side, fid in zip(("left", "right"), ik._leg_fid):
            T = pin.updateFramePlacement(ik.leg_model, ik.leg_data, fid).homogeneous
            np.testing.assert_allclose(T, full[f"{side}_ankle_roll_link"], rtol=0, atol=1e-12)


def test_the_leg_ik_rejects_non_finite_joints(sim_kin):
    from pipeline.frames import make_transform
    from sim.gait_legs import BENT_KNEE_SEED, LegIk, LegIkError

    ik = LegIk(sim_kin)
    seed = BENT_KNEE_SEED.copy()
    seed[3] = np.nan
    with pytest.raises(LegIkError, match="finite"):
        ik.solve(np.eye(4), {"left": make_transform(np.eye(3), np.zeros(3)), "right": np.eye(4)}, seed)


def test_the_executors_pose_helpers_match_the_pipelines_rotation_formulas():
    """The sonic executor's float versions of the quaternion and rotation-vector conversions give the pipeline's
    values (the same formulas) on random rotations, near the identity and near a half turn included."""
    from pipeline.frames import matrix_to_quat_wxyz, so3_exp, so3_log
    from sim.sonic_executor import _quat_wxyz, _rotation_vector

    rng = np.random.default_rng(5)
    angles = np.concatenate([rng.uniform(0.0, np.pi, 300), [0.0, 1e-9, np.pi - 1e-9]])
    for angle in angles:
        axis = rng.normal(size=3)
        R = so3_exp(axis / np.linalg.norm(axis) * angle)
        np.testing.assert_allclose(_quat_wxyz(R), matrix_to_quat_wxyz(R), rtol=0, atol=1e-15)
        np.testing.assert_allclose(_rotation_vector(R), so3_log(R), rtol=0, atol=1e-14)


def test_contiguous_index_sets_become_slices():
    from sim.executor import contiguous

    a = np.arange(10.0)
    assert contiguous(np.array([3, 4, 5])) == slice(3, 6)
    np.testing.assert_array_equal(a[contiguous(np.array([3, 4, 5]))], a[[3, 4, 5]])
    idx = np.array([1, 3, 4])
    assert not isinstance(contiguous(idx), slice)
    np.testing.assert_array_equal(a[contiguous(idx)], a[idx])
