"""Tests for pipeline/kinematics/g1.py (Pinocchio FK, Jacobians, IK) and pipeline/kinematics/reach.py."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from pipeline.frames import make_transform, rot_z
from pipeline.kinematics.g1 import (
    G1_JOINT_NAMES,
    READY_ARM_POSTURE,
    SONIC_VR_POINTS,
    WAIST_JOINT_NAMES,
    G1Kinematics,
    IkConfig,
    KinematicsError,
    arm_joint_names,
)
from pipeline.kinematics.reach import (
    ReachConfig,
    build_reach_region,
    load_or_build_reach_region,
    sample_contact_points,
)
from sim.g1_embedded import write_embedded_g1_mjcf

REPO_ROOT = Path(__file__).resolve().parents[1]
UNITREE_MJCF = Path(os.environ.get("CYBORACKET_G1_MJCF") or REPO_ROOT.parent / "shared/assets/unitree_g1/g1_29dof.xml")
MODEL_PATHS = [pytest.param("embedded", id="embedded")]
if UNITREE_MJCF.is_file():  # Unitree's own file, when present, must give the same answers
    MODEL_PATHS.append(pytest.param(str(UNITREE_MJCF), id="unitree"))


@pytest.fixture(scope="module")
def embedded_path(tmp_path_factory) -> Path:
    return write_embedded_g1_mjcf(tmp_path_factory.mktemp("g1"))


@pytest.fixture(scope="module", params=MODEL_PATHS)
def model_path(request, embedded_path) -> Path:
    return embedded_path if request.param == "embedded" else Path(request.param)


@pytest.fixture(scope="module")
def kin(model_path) -> G1Kinematics:
    return G1Kinematics.from_mjcf(model_path)


@pytest.fixture(scope="module")
def kin_embedded(embedded_path) -> G1Kinematics:
    return G1Kinematics.from_mjcf(embedded_path)


def _random_q(kin: G1Kinematics, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(kin.q_lower, kin.q_upper)


def _mujoco(model_path: Path):
    model = mujoco.MjModel.from_xml_path(str(model_path))
    return model, mujoco.MjData(model)


# --- model and ordering --------------------------------------------------------------------------------
def test_pinocchio_model_has_the_floating_g1(kin, model_path):
    assert (kin.model.nq, kin.model.nv) == (36, 35)
    model, _ = _mujoco(model_path)
    mujoco_order = tuple(model.joint(i).name for i in range(1, model.njnt))
    assert kin.joint_names == G1_JOINT_NAMES == mujoco_order
    np.testing.assert_allclose(kin.q_lower, model.jnt_range[1:, 0])
    np.testing.assert_allclose(kin.q_upper, model.jnt_range[1:, 1])


def test_pinocchio_q_round_trip(kin):
    q = _random_q(kin, np.random.default_rng(0))
    q_pin = kin.to_pinocchio_q(q)
    np.testing.assert_array_equal(q_pin[:7], [0, 0, 0, 0, 0, 0, 1])  # base at identity, quaternion xyzw
    np.testing.assert_array_equal(kin.from_pinocchio_q(q_pin), q)


# --- forward kinematics against MuJoCo -----------------------------------------------------------------
def test_forward_matches_mujoco(kin, model_path):
    """Pinocchio and MuJoCo agree on every body and SONIC point, with the pelvis anywhere in the world."""
    model, data = _mujoco(model_path)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = _random_q(kin, rng)
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        data.qpos[:3], data.qpos[3:7], data.qpos[7:] = rng.uniform(-3, 3, 3), quat, q
        mujoco.mj_kinematics(model, data)
        T_world_pelvis = make_transform(data.xmat[model.body("pelvis").id].reshape(3, 3), data.xpos[model.body("pelvis").id])
        poses = kin.forward(q, T_world_pelvis)
        for name in ("torso_link", "left_wrist_yaw_link", "right_wrist_yaw_link", "left_ankle_roll_link"):
            b = model.body(name).id
            np.testing.assert_allclose(poses[name][:3, 3], data.xpos[b], atol=1e-9)
            np.testing.assert_allclose(poses[name][:3, :3], data.xmat[b].reshape(3, 3), atol=1e-9)
        for point, (body, offset) in SONIC_VR_POINTS.items():
            b = model.body(body).id
            expected = data.xpos[b] + data.xmat[b].reshape(3, 3) @ np.asarray(offset)
            np.testing.assert_allclose(poses[point][:3, 3], expected, atol=1e-9)


def test_pelvis_frame_is_the_default(kin):
    q = kin.ready_q()
    in_pelvis = kin.forward(q)
    np.testing.assert_allclose(in_pelvis["pelvis"], np.eye(4), atol=1e-12)
    T_world_pelvis = make_transform(rot_z(0.7), np.array([3.0, -1.0, 0.79]))
    in_world = kin.forward(q, T_world_pelvis)
    for name in ("sonic_right_wrist", "torso_link"):
        np.testing.assert_allclose(in_world[name], T_world_pelvis @ in_pelvis[name], atol=1e-12)


def test_sonic_points_sit_at_sonic_offsets(kin):
    q = _random_q(kin, np.random.default_rng(2))
    left, right, head = kin.sonic_vr_points(q)
    T_torso = kin.frame_pose(q, "torso_link")
    np.testing.assert_allclose(head[:3, 3], T_torso[:3, 3] + 0.35 * T_torso[:3, 2], atol=1e-12)
    T_wrist = kin.frame_pose(q, "right_wrist_yaw_link")
    np.testing.assert_allclose(right[:3, 3], T_wrist[:3, :3] @ [0.18, 0.025, 0.0] + T_wrist[:3, 3], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(left[:3, 3] - kin.frame_pose(q, "left_wrist_yaw_link")[:3, 3]), np.hypot(0.18, 0.025))


def test_head_camera_pose(kin):
    from pipeline.perception.geometry import CameraMount

    mount = CameraMount()
    q = np.zeros(29)
    T_pelvis_camera = kin.T_pelvis_camera(q, mount)
    np.testing.assert_allclose(T_pelvis_camera, kin.T_pelvis_camera(q, mount.T_parent_camera(), "torso_link"))
    optical_axis = T_pelvis_camera[:3, 2]  # camera +z looks forward and slightly down at zero joints
    assert optical_axis[0] > 0.9 and -0.5 < optical_axis[2] < 0.0
    assert T_pelvis_camera[2, 3] > 0.4  # above the shoulders
    # Pitching the waist forward tips the camera down by the same angle.
    q[G1_JOINT_NAMES.index("waist_pitch_joint")] = 0.3
    tipped = kin.T_pelvis_camera(q, mount)[:3, 2]
    angle = np.arccos(np.clip(tipped @ optical_axis, -1, 1))
    np.testing.assert_allclose(angle, 0.3, atol=1e-9)


# --- Jacobians -----------------------------------------------------------------------------------------
def test_frame_jacobian_matches_finite_differences(kin):
    rng = np.random.default_rng(3)
    q = _random_q(kin, rng)
    for frame in ("sonic_right_wrist", "sonic_head", "left_wrist_yaw_link"):
        J = kin.frame_jacobian(q, frame)
        assert J.shape == (6, 29)
        T0 = kin.frame_pose(q, frame)
        eps = 1e-6
        for i in range(29):
            dq = np.zeros(29)
            dq[i] = eps
            T1 = kin.frame_pose(q + dq, frame)
            np.testing.assert_allclose((T1[:3, 3] - T0[:3, 3]) / eps, J[:3, i], atol=1e-5)
            np.testing.assert_allclose(pin.log3(T1[:3, :3] @ T0[:3, :3].T) / eps, J[3:, i], atol=1e-5)
    # The right wrist does not depend on the legs or the left arm.
    J = kin.frame_jacobian(q, "sonic_right_wrist")
    unrelated = [G1_JOINT_NAMES.index(n) for n in arm_joint_names("left")] + list(range(12))
    np.testing.assert_array_equal(J[:, unrelated], 0.0)


# --- inverse kinematics --------------------------------------------------------------------------------
def test_ik_reaches_targets_near_the_ready_pose(kin):
    rng = np.random.default_rng(4)
    q_ready = kin.ready_q()
    arm = [G1_JOINT_NAMES.index(n) for n in arm_joint_names("right")]
    for _ in range(20):
        q_goal = q_ready.copy()
        q_goal[arm] = np.clip(q_goal[arm] + rng.uniform(-0.5, 0.5, 7), kin.q_lower[arm], kin.q_upper[arm])
        target = kin.frame_pose(q_goal, "sonic_right_wrist")
        result = kin.solve_arm_ik("right", target, q_ready)
        assert result.converged
        reached = kin.frame_pose(result.q_joints, "sonic_right_wrist")
        assert np.linalg.norm(reached[:3, 3] - target[:3, 3]) < 1e-3
        np.testing.assert_allclose(result.position_error_m, np.linalg.norm(reached[:3, 3] - target[:3, 3]), atol=1e-12)
        untouched = np.setdiff1d(np.arange(29), arm)
        np.testing.assert_array_equal(result.q_joints[untouched], q_ready[untouched])


def test_ik_respects_limits_and_reports_an_unreachable_target(kin):
    target = make_transform(np.eye(3), np.array([2.0, -0.3, 0.1]))  # 2 m ahead: far beyond the arm
    result = kin.solve_arm_ik("right", target, kin.ready_q(), config=IkConfig(rotation_weight=0.0))
    assert not result.converged
    assert np.all(result.q_joints >= kin.q_lower - 1e-12) and np.all(result.q_joints <= kin.q_upper + 1e-12)
    # The best it can do is stretch towards the target: the residual is the distance beyond arm's length.
    shoulder = kin.frame_pose(kin.ready_q(), "right_shoulder_pitch_link")[:3, 3]
    assert result.position_error_m > np.linalg.norm(target[:3, 3] - shoulder) - 0.7


def test_ik_with_waist_moves_the_waist(kin):
    q_goal = kin.ready_q()
    q_goal[G1_JOINT_NAMES.index("waist_yaw_joint")] = 0.4
    q_goal[G1_JOINT_NAMES.index("waist_pitch_joint")] = 0.2
    target = kin.frame_pose(q_goal, "sonic_left_wrist")
    result = kin.solve_arm_ik("left", target, kin.ready_q(), use_waist=True)
    assert result.converged
    waist = [G1_JOINT_NAMES.index(n) for n in WAIST_JOINT_NAMES]
    assert np.any(np.abs(result.q_joints[waist]) > 0.05)
    np.testing.assert_allclose(kin.frame_pose(result.q_joints, "sonic_left_wrist")[:3, 3], target[:3, 3], atol=1e-3)


def test_ready_posture_holds_the_racket_forward_right(kin):
    q = kin.ready_q()
    assert set(READY_ARM_POSTURE) == set(arm_joint_names("left") + arm_joint_names("right"))
    assert np.all(q >= kin.q_lower) and np.all(q <= kin.q_upper)
    left, right, head = kin.sonic_vr_points(q)
    assert right[0, 3] > 0.3 and right[1, 3] < -0.15 and -0.1 < right[2, 3] < 0.3
    assert right[:3, 0] @ np.array([1.0, 0.0, 0.0]) > 0.8  # the hand (racket) points forward
    assert left[1, 3] > 0.1 and left[2, 3] < right[2, 3]  # left arm relaxed on its own side, lower


def test_bad_inputs_raise_clear_errors(kin):
    with pytest.raises(KinematicsError, match="29 finite values"):
        kin.forward(np.zeros(28))
    with pytest.raises(KinematicsError, match="valid frames:.*right_wrist_yaw_link"):
        kin.frame_pose(np.zeros(29), "right_hand_palm")
    with pytest.raises(KinematicsError, match="'left' or 'right'"):
        kin.solve_arm_ik("middle", np.eye(4), np.zeros(29))
    with pytest.raises(KinematicsError, match="not found"):
        G1Kinematics.from_mjcf("/nonexistent/g1.xml")


def test_kinematics_core_imports_no_simulator():
    code = "import sys, pipeline.kinematics.g1, pipeline.kinematics.reach; assert 'mujoco' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO_ROOT)


# --- reachability --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def region(kin_embedded):
    return build_reach_region(kin_embedded, ReachConfig())


def test_sampled_hand_positions_are_reachable(kin_embedded, region):
    """Fresh random in-limit arm (+ waist) configurations put the contact point inside the region."""
    _, points = sample_contact_points(kin_embedded, ReachConfig(num_samples=2000, seed=99))
    inside = region.contains(points)
    assert inside.mean() > 0.995
    assert np.max(region.distance_outside(points)) <= region.voxel_size_m
    assert region.contains(kin_embedded.frame_pose(kin_embedded.ready_q(), "sonic_right_wrist")[:3, 3])


def test_far_points_are_outside(region):
    far = np.array([2.0, -0.3, 0.1])
    assert not region.contains(far)
    assert 1.0 < region.distance_outside(far) < 2.0
    assert not region.contains(np.array([0.0, 0.0, 3.0]))
    assert region.distance_outside(np.zeros(3) + [0.0, 0.0, 3.0]) > 1.5


def test_right_arm_region_is_on_the_right(kin_embedded, region):
    centres = region.occupied_centres()
    assert np.mean(centres[:, 1]) < 0.0 and region.summary.fraction_right > 0.5
    arm_only = build_reach_region(kin_embedded, ReachConfig(include_waist=False, num_samples=20_000))
    assert arm_only.summary.fraction_right > 0.6
    assert arm_only.summary.volume_m3 < region.summary.volume_m3  # the waist adds reach


def test_reach_summary_is_physical(kin_embedded, region):
    s = region.summary
    # Upper bound on the radius from the shoulder: the fully stretched chain, i.e. the sum of the
    # joint-to-joint offsets from the shoulder pitch joint to the SONIC point (triangle inequality).
    model = kin_embedded.model
    chain = arm_joint_names("right")[1:]  # offsets of shoulder roll ... wrist yaw from their parents
    link_sum = sum(np.linalg.norm(model.jointPlacements[model.getJointId(n)].translation) for n in chain)
    arm_length = link_sum + np.hypot(0.18, 0.025)
    assert 0.5 < s.max_radius_m
    arm_only = build_reach_region(kin_embedded, ReachConfig(include_waist=False, num_samples=20_000))
    assert 0.9 * arm_length < arm_only.summary.max_radius_m <= arm_length
    assert s.z_min_m < -0.2 and s.z_max_m > 0.7  # from below the pelvis to above the head
    assert s.x_max_m > 0.5 and s.y_min_m < -0.6


def test_racket_offset_extends_the_reach(kin_embedded):
    base = build_reach_region(kin_embedded, ReachConfig(include_waist=False, num_samples=20_000))
    racket = build_reach_region(kin_embedded, ReachConfig(include_waist=False, num_samples=20_000, racket_offset_m=0.3))
    gain = racket.summary.max_radius_m - base.summary.max_radius_m
    assert 0.2 < gain <= 0.3 + 1e-6


def test_reach_cache_round_trip(kin_embedded, tmp_path):
    config = ReachConfig(num_samples=5000)
    first = load_or_build_reach_region(kin_embedded, config, cache_dir=tmp_path)
    files = list(tmp_path.glob("reach_right_*.npz"))
    assert len(files) == 1
    second = load_or_build_reach_region(kin_embedded, config, cache_dir=tmp_path)
    np.testing.assert_array_equal(first.occupancy, second.occupancy)
    assert first.summary == pytest.approx(second.summary)
    load_or_build_reach_region(kin_embedded, ReachConfig(num_samples=5000, seed=1), cache_dir=tmp_path)
    assert len(list(tmp_path.glob("reach_right_*.npz"))) == 2
