"""The embedded Unitree G1 29-DoF model: built with MuJoCo's MjSpec from the committed numeric table.

The embedded G1 has Unitree's kinematic tree, inertias, joint ranges, torque limits, actuators,
sensors and the ``imu`` site, with one box or capsule per link in place of the meshes, so the
project runs where Unitree's files are not installed. Geoms are named (``left_foot``,
``right_foot``, ``left_hand``, ``right_hand``, ``<mesh>_geom``) so a scene builder can find them.

Collision filtering: the primitives overlap at the joints, so robot geoms use
``contype = ROBOT_CONTYPE`` (bit 1) and ``conaffinity = 1``. They therefore touch anything with
the default contype 1 (floor, ball, net, racket) but never each other.
"""
from __future__ import annotations

import hashlib
import logging
import os
import tempfile
from pathlib import Path

import mujoco
import numpy as np

from sim import g1_embedded_data as table

log = logging.getLogger(__name__)

ROBOT_CONTYPE = 2
ROBOT_CONAFFINITY = 1
FOOT_GEOM_NAMES = ("left_foot", "right_foot")
HAND_GEOM_NAMES = ("left_hand", "right_hand")
FREEJOINT_NAME = "floating_base_joint"
ROOT_BODY_NAME = "pelvis"
FOOT_FRICTION = (1.0, 0.005, 0.0001)

_GEOM_TYPES = {"box": mujoco.mjtGeom.mjGEOM_BOX, "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE}


def _enum_by_suffix(enum_type, prefix: str, suffix: str):
    """Look up a MuJoCo enum member from the lower-case suffix stored in the table."""
    try:
        return getattr(enum_type, prefix + suffix.upper())
    except AttributeError as exc:
        raise ValueError(f"unknown {enum_type.__name__} {suffix!r} in sim/g1_embedded_data.py") from exc


def build_embedded_g1_spec() -> mujoco.MjSpec:
    """A fresh MjSpec of the embedded G1 (pelvis with a free joint at Unitree's 0.793 m, no floor)."""
    spec = mujoco.MjSpec()
    spec.modelname = f"{table.MODEL_NAME}_embedded"
    spec.compiler.degree = False
    spec.compiler.autolimits = True

    bodies: dict[str, mujoco.MjsBody] = {"world": spec.worldbody}
    for row in table.BODIES:
        parent = bodies[row.parent]
        body = parent.add_body(
            name=row.name,
            pos=list(row.pos),
            quat=list(row.quat),
            mass=row.mass,
            ipos=list(row.ipos),
            iquat=list(row.iquat),
            inertia=list(row.diaginertia),
        )
        body.explicitinertial = True
        bodies[row.name] = body
    bodies[ROOT_BODY_NAME].add_freejoint(name=FREEJOINT_NAME)

    for row in table.JOINTS:
        joint = bodies[row.body].add_joint(
            name=row.name,
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=list(row.axis),
            range=list(row.range),
            damping=row.damping,
            armature=row.armature,
            frictionloss=row.frictionloss,
        )
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.actfrcrange = list(row.actfrcrange)
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE

    for row in table.GEOMS:
        is_foot = row.name in FOOT_GEOM_NAMES
        bodies[row.body].add_geom(
            name=row.name,
            type=_GEOM_TYPES[row.type],
            size=list(row.size) + [0.0] * (3 - len(row.size)),
            pos=list(row.pos),
            quat=list(row.quat),
            rgba=list(row.rgba),
            contype=ROBOT_CONTYPE,
            conaffinity=ROBOT_CONAFFINITY,
            # The body inertia is explicit; geoms must not add mass.
            density=0.0,
            friction=list(FOOT_FRICTION) if is_foot else [1.0, 0.005, 0.0001],
            condim=3,
        )

    for row in table.SITES:
        bodies[row.body].add_site(name=row.name, pos=list(row.pos), size=[row.size, 0.0, 0.0])

    for row in table.ACTUATORS:
        act = spec.add_actuator(name=row.name, target=row.joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_motor()
        act.ctrlrange = list(row.ctrlrange)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE

    for row in table.SENSORS:
        sensor = spec.add_sensor(
            name=row.name,
            type=_enum_by_suffix(mujoco.mjtSensor, "mjSENS_", row.type),
            objtype=_enum_by_suffix(mujoco.mjtObj, "mjOBJ_", row.objtype),
            objname=row.objname,
        )
        sensor.noise = row.noise
        sensor.cutoff = row.cutoff
    return spec


def embedded_g1_xml() -> str:
    """MJCF text of the embedded G1 (compiled once so MuJoCo validates it)."""
    spec = build_embedded_g1_spec()
    spec.compile()
    return spec.to_xml()


def default_cache_dir() -> Path:
    """Directory for generated files: $CYBORACKET_CACHE_DIR, else $XDG_CACHE_HOME/cyboracket, else tmp."""
    explicit = os.environ.get("CYBORACKET_CACHE_DIR")
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg:
        return Path(xdg) / "cyboracket"
    return Path(tempfile.gettempdir()) / "cyboracket"


def write_embedded_g1_mjcf(cache_dir: str | Path | None = None) -> Path:
    """Write the embedded G1 MJCF to ``cache_dir`` (keyed by a content hash) and return its path.

    The file is reused when it already exists; it is written atomically so concurrent processes
    never read half a file. Pinocchio's ``buildModelFromMJCF`` and MuJoCo both load it.
    """
    xml = embedded_g1_xml()
    digest = hashlib.sha256(xml.encode()).hexdigest()[:16]
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"g1_29dof_embedded_{digest}.xml"
    if path.is_file() and path.read_text() == xml:
        return path
    fd, tmp_name = tempfile.mkstemp(dir=directory, prefix=".g1_embedded_", suffix=".xml")
    with os.fdopen(fd, "w") as handle:
        handle.write(xml)
    os.replace(tmp_name, path)
    log.info("wrote embedded G1 MJCF to %s", path)
    return path


def standing_pelvis_height_m(model: mujoco.MjModel | None = None) -> float:
    """Pelvis height [m] at which the feet boxes of the embedded G1 touch z = 0 with all joints at zero."""
    if model is None:
        model = build_embedded_g1_spec().compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    pelvis_z = data.xpos[model.body(ROOT_BODY_NAME).id][2]
    lowest = np.inf
    for name in FOOT_GEOM_NAMES:
        geom = model.geom(name)
        R = data.geom_xmat[geom.id].reshape(3, 3)
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * geom.size
        lowest = min(lowest, float(np.min((corners @ R.T + data.geom_xpos[geom.id])[:, 2])))
    return float(pelvis_z - lowest)
