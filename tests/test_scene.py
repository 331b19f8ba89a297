"""Scene assembly: what the compiled MuJoCo model contains, and racket-ball contact that really happens."""
from __future__ import annotations

import os

import numpy as np
import pytest

from pipeline.court import Court
from pipeline.perception.geometry import CameraIntrinsics, CameraMount
from sim.scene import HEAD_CAMERA, ROBOT_COLLISION_GROUP, ROBOT_MESH_GROUP
from sim.world import SimWorld


@pytest.fixture(scope="module")
def world() -> SimWorld:
    return SimWorld()


def test_model_has_robot_ball_racket_camera(world: SimWorld):
    m = world.model
    assert len(world.joint_names) == 29 and world.joint_names[0] == "left_hip_pitch_joint"
    assert m.body("ball").mass[0] == pytest.approx(0.057)
    assert m.geom("ball_geom").size[0] == pytest.approx(0.0335)
    racket = m.body("racket")
    assert m.body(racket.parentid[0]).name == "right_wrist_yaw_link"
    assert m.body_mass[racket.id] == pytest.approx(0.3, abs=0.02)
    assert m.camera(HEAD_CAMERA).id >= 0
    np.testing.assert_allclose(m.cam_fovy[m.camera(HEAD_CAMERA).id], np.rad2deg(CameraIntrinsics.d455().vfov_rad))


def test_robot_geom_groups_split_visual_and_collision(world: SimWorld):
    m = world.model
    robot_bodies = {m.body(n).id for n in ("pelvis", "torso_link", "left_knee_link")}
    groups = {int(m.geom_group[g]) for g in range(m.ngeom) if m.geom_bodyid[g] in robot_bodies}
    if world.info.has_meshes:
        assert groups == {ROBOT_MESH_GROUP, ROBOT_COLLISION_GROUP}
    else:
        assert groups == {ROBOT_MESH_GROUP}
    # Nothing collides through contype/conaffinity: the ball only meets explicit pairs.
    assert not np.any(m.geom_contype) and not np.any(m.geom_conaffinity)


def test_head_camera_pose_matches_mount_on_torso(world: SimWorld):
    world.reset()
    T_world_torso = world.body_pose(world.torso_body_id)
    expected = T_world_torso @ CameraMount().T_parent_camera()
    np.testing.assert_allclose(world.head_camera_pose(), expected, atol=1e-9)
    # The optical axis looks forward (+x) and a little down.
    z_axis = world.head_camera_pose()[:3, 2]
    assert z_axis[0] > 0.9 and z_axis[2] < 0


def test_net_blocks_a_low_ball_and_has_itf_height(world: SimWorld):
    court = Court()
    m = world.model
    top = max(m.geom_pos[m.geom(n).id][2] + m.geom_size[m.geom(n).id][2] for n in world.info.net_geoms)
    assert top == pytest.approx(court.net_height_post_m, abs=0.03)
    centre = min(m.geom_pos[m.geom(n).id][2] + m.geom_size[m.geom(n).id][2] for n in world.info.net_geoms)
    assert centre == pytest.approx(court.net_height_centre_m, abs=0.03)
    world.reset()
    world.set_ball(np.array([court.net_x_m - 2.0, 0.0, 0.5]), np.array([12.0, 0.0, 0.0]))
    contacts = world.step(400)
    assert any(c.geom in world.info.net_geoms for c in contacts)
    p, _ = world.ball_state()
    assert p[0] < court.net_x_m  # stopped by the net, did not pass


def test_ball_aimed_at_strings_registers_a_racket_hit_and_bounces_back(world: SimWorld):
    world.reset()
    T_world_racket = world.body_pose(world.model.body("racket").id)
    centre = T_world_racket[:3, :3] @ world.config.racket.p_wrist_strings_centre_m + T_world_racket[:3, 3]
    normal = T_world_racket[:3, :3] @ world.config.racket.n_wrist_face
    # Launch along the face normal from 1 m away, fast, against gravity's sag (short flight).
    start = centre + normal * 1.0
    world.set_ball(start, -normal * 15.0)
    hit, v_after = False, None
    for _ in range(200):
        contacts = world.step(1)
        if any(c.geom in world.info.racket_geoms for c in contacts):
            hit = True
        elif hit:
            _, v_after = world.ball_state()
            break
    assert hit, "the ball flew through the racket"
    assert v_after is not None and float(v_after @ normal) > 3.0  # rebounded off the strings


@pytest.mark.skipif(os.environ.get("CYBORACKET_G1_MJCF") is None, reason="Unitree's G1 MJCF not configured")
def test_meshed_model_from_env_is_used(world: SimWorld):
    assert world.info.has_meshes and world.info.g1_kind in ("env", "explicit")
