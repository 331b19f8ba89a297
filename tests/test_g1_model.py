"""Tests for sim/g1_model.py (resolution order, errors) and sim/g1_embedded.py (the embedded G1)."""
from __future__ import annotations

import importlib.machinery
import os
from pathlib import Path

import mujoco
import numpy as np
import pytest

from pipeline.kinematics.g1 import G1_JOINT_NAMES
from sim import g1_model
from sim.g1_embedded import (
    FOOT_GEOM_NAMES,
    HAND_GEOM_NAMES,
    build_embedded_g1_spec,
    standing_pelvis_height_m,
    write_embedded_g1_mjcf,
)
from sim.g1_model import G1_MJCF_ENV_VAR, G1ModelNotFoundError, resolve_g1_mjcf

REPO_ROOT = Path(__file__).resolve().parents[1]


def _unitree_mjcf() -> Path | None:
    candidates = [os.environ.get(G1_MJCF_ENV_VAR), REPO_ROOT.parent / "shared/assets/unitree_g1/g1_29dof.xml"]
    for candidate in candidates:
        if candidate and Path(candidate).is_file():
            return Path(candidate)
    return None


UNITREE_MJCF = _unitree_mjcf()
needs_unitree = pytest.mark.skipif(UNITREE_MJCF is None, reason="Unitree's g1_29dof.xml not available")


@pytest.fixture(scope="module")
def embedded_model() -> mujoco.MjModel:
    return build_embedded_g1_spec().compile()


@pytest.fixture
def no_model_env(monkeypatch, tmp_path):
    """No env var, no mjlab, and a private cache dir for the embedded model."""
    monkeypatch.delenv(G1_MJCF_ENV_VAR, raising=False)
    monkeypatch.setenv("CYBORACKET_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(g1_model.importlib.util, "find_spec", lambda name: None)
    return tmp_path


def _fake_mjlab(monkeypatch, root: Path) -> Path:
    """Pretend mjlab is installed at root/mjlab with its G1 asset; returns the asset path."""
    package_dir = root / "mjlab"
    asset = package_dir / g1_model.MJLAB_G1_RELATIVE_PATH
    asset.parent.mkdir(parents=True)
    asset.write_text('<mujoco><asset><mesh name="m" file="m.stl"/></asset></mujoco>')
    spec = importlib.machinery.ModuleSpec("mjlab", None, is_package=True)
    spec.submodule_search_locations = [str(package_dir)]
    monkeypatch.setattr(g1_model.importlib.util, "find_spec", lambda name: spec if name == "mjlab" else None)
    return asset


# --- resolution order ------------------------------------------------------------------------------------
def test_embedded_is_the_last_resort(no_model_env):
    source = resolve_g1_mjcf()
    assert source.kind == "embedded" and not source.has_meshes
    assert source.path.is_file() and source.path.parent == no_model_env / "cache"
    model = mujoco.MjModel.from_xml_path(str(source.path))
    assert model.nq == 36 and model.nv == 35


def test_mjlab_before_embedded(no_model_env, monkeypatch):
    asset = _fake_mjlab(monkeypatch, no_model_env)
    source = resolve_g1_mjcf()
    assert source.kind == "mjlab" and source.path == asset.resolve() and source.has_meshes


def test_env_before_mjlab(no_model_env, monkeypatch):
    _fake_mjlab(monkeypatch, no_model_env)
    env_file = no_model_env / "env_g1.xml"
    env_file.write_text("<mujoco/>")
    monkeypatch.setenv(G1_MJCF_ENV_VAR, str(env_file))
    source = resolve_g1_mjcf()
    assert source.kind == "env" and source.path == env_file.resolve() and not source.has_meshes


def test_explicit_before_env(no_model_env, monkeypatch):
    env_file, explicit = no_model_env / "env.xml", no_model_env / "explicit.xml"
    env_file.write_text("<mujoco/>")
    explicit.write_text("<mujoco/>")
    monkeypatch.setenv(G1_MJCF_ENV_VAR, str(env_file))
    assert resolve_g1_mjcf(explicit) == g1_model.G1ModelSource(path=explicit.resolve(), kind="explicit", has_meshes=False)
    assert resolve_g1_mjcf(str(explicit)).kind == "explicit"


def test_missing_explicit_path_is_a_clear_error(no_model_env):
    bad = no_model_env / "nowhere" / "g1.xml"
    with pytest.raises(G1ModelNotFoundError) as info:
        resolve_g1_mjcf(bad)
    message = str(info.value)
    assert str(bad) in message and "CYBORACKET_G1_MJCF" in message and "embedded" in message
    assert isinstance(info.value, FileNotFoundError)


def test_missing_env_path_does_not_fall_back(no_model_env, monkeypatch):
    monkeypatch.setenv(G1_MJCF_ENV_VAR, str(no_model_env / "missing.xml"))
    with pytest.raises(G1ModelNotFoundError, match="missing.xml"):
        resolve_g1_mjcf()


def test_embedded_cache_is_keyed_by_content(tmp_path):
    first = write_embedded_g1_mjcf(tmp_path)
    second = write_embedded_g1_mjcf(tmp_path)
    assert first == second and len(list(tmp_path.glob("*.xml"))) == 1
    assert first.name.startswith("g1_29dof_embedded_") and len(first.stem.rsplit("_", 1)[1]) == 16


# --- the embedded model on its own ---------------------------------------------------------------------
def test_embedded_structure(embedded_model):
    m = embedded_model
    assert (m.nq, m.nv, m.nu, m.njnt) == (36, 35, 29, 30)
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE and m.body(m.jnt_bodyid[0]).name == "pelvis"
    hinge_names = tuple(m.joint(i).name for i in range(1, m.njnt))
    assert hinge_names == G1_JOINT_NAMES
    assert m.site("imu").bodyid == m.body("pelvis").id
    assert m.body("torso_link").id > 0
    for name in FOOT_GEOM_NAMES + HAND_GEOM_NAMES:
        assert int(m.geom(name).type[0]) in (mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CAPSULE)
    assert not np.any(m.geom_type == mujoco.mjtGeom.mjGEOM_MESH)
    # Torque limits hold on every hinge and every motor.
    assert np.all(m.jnt_actfrclimited[1:]) and np.all(m.jnt_actfrcrange[1:, 1] >= 5.0)
    np.testing.assert_allclose(m.actuator_ctrlrange[:, 1], m.jnt_actfrcrange[m.actuator_trnid[:, 0], 1])


def test_embedded_mass_is_the_g1s(embedded_model):
    # Unitree quotes about 35 kg for the G1 without hands; geoms carry no mass of their own.
    assert 34.0 < mujoco.mj_getTotalmass(embedded_model) < 36.0
    assert np.all(embedded_model.geom_size[:, 0] > 0)


def _scene_with_floor() -> tuple[mujoco.MjModel, mujoco.MjData]:
    spec = build_embedded_g1_spec()
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1])
    model = spec.compile()
    return model, mujoco.MjData(model)


def test_feet_stand_flat_on_the_floor(embedded_model):
    height = standing_pelvis_height_m(embedded_model)
    assert 0.75 < height < 0.82  # G1 nominal standing pelvis height is about 0.79 m
    model, data = _scene_with_floor()
    floor = model.geom("floor").id
    foot_ids = {model.geom(n).id for n in FOOT_GEOM_NAMES}
    # 1 mm above the floor: nothing touches; 3 mm into it: both feet and only the feet touch.
    for dz, expected in ((0.001, set()), (-0.003, foot_ids)):
        data.qpos[:7] = [0, 0, height + dz, 1, 0, 0, 0]
        mujoco.mj_forward(model, data)
        touching = {int(g) for c in data.contact[: data.ncon] for g in (c.geom1, c.geom2) if g != floor}
        assert touching == expected
    # The sole is flat: all four bottom corners of each foot box at the same height.
    for name in FOOT_GEOM_NAMES:
        g = model.geom(name)
        R = data.geom_xmat[g.id].reshape(3, 3)
        corners = np.array([[sx, sy, -1] for sx in (-1, 1) for sy in (-1, 1)]) * g.size
        z = (corners @ R.T + data.geom_xpos[g.id])[:, 2]
        assert np.ptp(z) < 1e-3


def test_robot_geoms_never_collide_with_each_other():
    model, data = _scene_with_floor()
    data.qpos[:7] = [0, 0, 2.0, 1, 0, 0, 0]  # in the air, legs crossed into each other
    data.qpos[7 + G1_JOINT_NAMES.index("left_hip_roll_joint")] = -0.5
    data.qpos[7 + G1_JOINT_NAMES.index("right_hip_roll_joint")] = 0.5
    mujoco.mj_forward(model, data)
    assert data.ncon == 0


def test_embedded_drop_lands_on_its_feet():
    """Dropped upright from 5 cm (unactuated), it lands on both feet: 0.3 s later the pelvis is back
    near its standing height and only the soles touch the floor."""
    model, data = _scene_with_floor()
    height = standing_pelvis_height_m()
    data.qpos[:7] = [0, 0, height + 0.05, 1, 0, 0, 0]
    mujoco.mj_forward(model, data)
    for _ in range(int(0.3 / model.opt.timestep)):
        mujoco.mj_step(model, data)
    assert abs(data.qpos[2] - height) < 0.02
    floor = model.geom("floor").id
    touching = {model.geom(int(g)).name for c in data.contact[: data.ncon] for g in (c.geom1, c.geom2) if g != floor}
    assert touching == set(FOOT_GEOM_NAMES)


# --- agreement with Unitree's MJCF -----------------------------------------------------------------------
@needs_unitree
def test_embedded_matches_unitree_kinematics(embedded_model):
    unitree = mujoco.MjModel.from_xml_path(str(UNITREE_MJCF))
    emb = embedded_model
    assert tuple(unitree.joint(i).name for i in range(unitree.njnt)) == tuple(emb.joint(i).name for i in range(emb.njnt))
    np.testing.assert_allclose(emb.jnt_range, unitree.jnt_range, atol=1e-6)
    np.testing.assert_allclose(emb.jnt_axis, unitree.jnt_axis, atol=1e-9)
    np.testing.assert_allclose(emb.jnt_actfrcrange, unitree.jnt_actfrcrange, atol=1e-6)
    np.testing.assert_allclose(mujoco.mj_getTotalmass(emb), mujoco.mj_getTotalmass(unitree), rtol=1e-6)
    np.testing.assert_allclose(emb.body_mass, unitree.body_mass, rtol=1e-5)
    np.testing.assert_allclose(emb.body_inertia, unitree.body_inertia, rtol=1e-4, atol=1e-9)

    # Same standing height: Unitree's lowest foot contact sphere and our sole are at the same depth.
    d_uni = mujoco.MjData(unitree)
    mujoco.mj_kinematics(unitree, d_uni)
    spheres = unitree.geom_type == mujoco.mjtGeom.mjGEOM_SPHERE
    unitree_sole_z = np.min(d_uni.geom_xpos[spheres, 2] - unitree.geom_size[spheres, 0])
    unitree_height = d_uni.xpos[unitree.body("pelvis").id][2] - unitree_sole_z
    assert abs(unitree_height - standing_pelvis_height_m(emb)) < 1e-3

    rng = np.random.default_rng(7)
    d_emb, d_uni = mujoco.MjData(emb), mujoco.MjData(unitree)
    bodies = ("left_wrist_yaw_link", "right_wrist_yaw_link", "torso_link")
    for _ in range(50):
        q = rng.uniform(unitree.jnt_range[1:, 0], unitree.jnt_range[1:, 1])
        quat = rng.normal(size=4)
        base = np.concatenate([rng.uniform(-1, 1, 3), quat / np.linalg.norm(quat)])
        for model, data in ((emb, d_emb), (unitree, d_uni)):
            data.qpos[:7], data.qpos[7:] = base, q
            mujoco.mj_kinematics(model, data)
        for name in bodies:
            gap = np.linalg.norm(d_emb.xpos[emb.body(name).id] - d_uni.xpos[unitree.body(name).id])
            assert gap < 0.01, f"{name} differs by {gap:.4f} m"
