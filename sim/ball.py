"""Tennis-ball physics in MuJoCo: the estimator's drag each step and contacts tuned to its bounce.

Flight: MuJoCo integrates gravity; the drag part of the estimator's model
a(v) = g - k1 v - k2 |v| v (pipeline.estimation.dynamics) is applied as an external force
m (-k1 v - k2 |v| v) through ``xfrc_applied`` before every step, with the same k1, k2.

Court bounce: :class:`FloorBounce` applies the estimator's bounce map exactly
(v_z+ = -e v_z-, slide-or-grip friction mu, grip ratio; pipeline.estimation.dynamics) at the
step where the ball reaches the court, with the penetration reflected. A MuJoCo contact of a
few steps loses a phase-dependent 0-15 % of the rebound, too much for the +/-0.03 the
estimator's e must hold, so the floor is the one contact handled outside MuJoCo.

Racket and net: explicit MuJoCo contact pairs whose
``solref`` is given in the direct (-stiffness, -damping) form. A linear spring-damper in
constraint space has restitution e = exp(-pi zeta / sqrt(1 - zeta^2)); the discrete-time
solver adds a little energy, so :func:`calibrate_contact_damping` bisects the damping on a
one-ball MuJoCo model at the scene's timestep until the measured vertical restitution
equals the configured e (for a contact starting at the step boundary; the phase of the
first contact step can take up to about 0.1 off it). The ball has a hollow-shell inertia
(I = 2/3 m r^2) so friction on the strings spins it plausibly.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from pipeline.estimation.dynamics import BallModel, bounce_velocity
from pipeline.frames import GRAVITY_MPS2

BALL_BODY = "ball"
BALL_GEOM = "ball_geom"
BALL_JOINT = "ball_free"


@dataclass(frozen=True, kw_only=True)
class BallPhysicsConfig:
    """Simulated tennis ball.

    model: the estimator's ball model (g, k1 [1/s], k2 [1/m], floor restitution e, radius [m])
    mass_kg: ball mass [kg] (ITF 0.056-0.0594)
    contact_stiffness: contact spring in constraint space [1/s^2]; sets contact duration
        pi / sqrt(k) (about 5 ms at 4e5) and how deep a fast ball presses into the strings
    racket_restitution: normal restitution ball-strings for a rigidly held racket [-]
    racket_friction: Coulomb friction ball-strings [-]
    net_restitution: normal restitution ball-net [-] (a net absorbs the ball)
    net_stiffness: contact spring ball-net [1/s^2] (softer, so a low e stays reachable)
    net_friction: Coulomb friction ball-net [-]
    calibration_speed_mps: impact speed at which the contact damping is calibrated [m/s]
    """

    model: BallModel = field(default_factory=BallModel)
    mass_kg: float = 0.057
    contact_stiffness: float = 4.0e5
    racket_restitution: float = 0.85
    racket_friction: float = 0.4
    net_restitution: float = 0.2
    net_stiffness: float = 1.0e5
    net_friction: float = 1.0
    calibration_speed_mps: float = 8.0

    def __post_init__(self) -> None:
        if self.mass_kg <= 0 or self.contact_stiffness <= 0:
            raise ValueError(f"mass and contact stiffness must be > 0, got {self.mass_kg}, {self.contact_stiffness}")
        for name in ("racket_restitution", "net_restitution"):
            e = getattr(self, name)
            if not 0.0 < e < 1.0:
                raise ValueError(f"{name} must lie in (0, 1), got {e}")

    @property
    def radius_m(self) -> float:
        """Ball radius [m]."""
        return self.model.radius_m

    @property
    def shell_inertia_kgm2(self) -> float:
        """Moment of inertia of a thin spherical shell, 2/3 m r^2 [kg m^2]."""
        return 2.0 / 3.0 * self.mass_kg * self.radius_m**2


def drag_force_world(v_world: np.ndarray, mass_kg: float, model: BallModel) -> np.ndarray:
    """Aerodynamic force m (-k1 v - k2 |v| v) [N] for a ball velocity v_world (3,) [m/s]."""
    v = np.asarray(v_world, dtype=float)
    speed = math.sqrt(float(v @ v))
    return -mass_kg * (model.k1_per_s + model.k2_per_m * speed) * v


def damping_ratio_for_restitution(e: float) -> float:
    """zeta of a linear spring-damper whose bounce has restitution e: e = exp(-pi zeta / sqrt(1 - zeta^2))."""
    if not 0.0 < e < 1.0:
        raise ValueError(f"restitution must lie in (0, 1), got {e}")
    log_e = math.log(e)
    return -log_e / math.sqrt(math.pi**2 + log_e**2)


def _drop_restitution(
    stiffness: float, damping: float, timestep_s: float, speed_mps: float, gravity_mps2: float = GRAVITY_MPS2, condim: int = 3
) -> float:
    """Vertical restitution of one MuJoCo bounce of a sphere on a plane with solref (-k, -b)."""
    spec = mujoco.MjSpec()
    spec.option.timestep = timestep_s
    spec.option.gravity = [0.0, 0.0, -gravity_mps2]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    plane = spec.worldbody.add_geom(name="plane", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1.0, 1.0, 0.1])
    plane.contype = plane.conaffinity = 0
    body = spec.worldbody.add_body(name="b", pos=[0.0, 0.0, 0.1])
    body.add_freejoint()
    sphere = body.add_geom(name="s", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.03, 0.0, 0.0], mass=0.057)
    sphere.contype = sphere.conaffinity = 0
    pair = spec.add_pair(geomname1="plane", geomname2="s")
    pair.condim = condim
    pair.friction = [0.6, 0.6, 0.005, 0.0001, 0.0001]
    pair.solref = [-stiffness, -damping]
    pair.solimp = list(CONTACT_SOLIMP)
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qpos[2] = 0.03 + 1e-4
    data.qvel[2] = -speed_mps
    touched = False
    for _ in range(10_000):
        mujoco.mj_step(model, data)
        if data.ncon > 0:
            touched = True
        elif touched:
            break
    return float(data.qvel[2] / speed_mps)


MAX_DAMPING_TIMESTEP_PRODUCT = 0.6
# Nearly constant, nearly hard impedance: the bounce is then set by solref alone.
CONTACT_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)


@functools.lru_cache(maxsize=64)
def calibrate_contact_damping(stiffness: float, restitution: float, timestep_s: float, speed_mps: float = 8.0) -> float:
    """Damping b [1/s] for solref (-k, -b) whose simulated bounce has the given restitution.

    Starts from the continuous-time value 2 zeta sqrt(k) and bisects on a one-ball MuJoCo
    model at this timestep (measured e falls monotonically with b). Cached per argument set.
    """
    b0 = 2.0 * damping_ratio_for_restitution(restitution) * math.sqrt(stiffness)
    # Past b dt ~ 0.6 the discrete contact turns unstable and e rises again: stay below.
    lo, hi = 0.0, min(4.0 * b0 + 1.0, MAX_DAMPING_TIMESTEP_PRODUCT / timestep_s)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if _drop_restitution(stiffness, mid, timestep_s, speed_mps) > restitution:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-4 * b0:
            break
    b = 0.5 * (lo + hi)
    achieved = _drop_restitution(stiffness, b, timestep_s, speed_mps)
    if abs(achieved - restitution) > 0.01:
        raise ValueError(
            f"restitution {restitution} is out of reach for stiffness {stiffness} at timestep {timestep_s} s "
            f"(closest {achieved:.3f}); lower the stiffness or the timestep"
        )
    return b


def contact_solref(stiffness: float, restitution: float, timestep_s: float, speed_mps: float) -> list[float]:
    """solref (-k, -b) in MuJoCo's direct form for a contact with this restitution."""
    return [-stiffness, -calibrate_contact_damping(stiffness, restitution, timestep_s, speed_mps)]


class BallDrag:
    """Applies the estimator's drag to the ball body before each MuJoCo step."""

    def __init__(self, model: mujoco.MjModel, config: BallPhysicsConfig) -> None:
        self._config = config
        self._body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, BALL_BODY)
        joint_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, BALL_JOINT)
        if self._body_id < 0 or joint_id < 0:
            raise KeyError(f"model has no body {BALL_BODY!r} with free joint {BALL_JOINT!r}")
        self._dof = int(model.jnt_dofadr[joint_id])

    def apply(self, data: mujoco.MjData) -> None:
        """Write m (-k1 v - k2 |v| v) into xfrc_applied of the ball (force at its centre of mass)."""
        v_world = data.qvel[self._dof : self._dof + 3]
        data.xfrc_applied[self._body_id, :3] = drag_force_world(v_world, self._config.mass_kg, self._config.model)
        data.xfrc_applied[self._body_id, 3:] = 0.0


class FloorBounce:
    """The ball-court bounce as an exact impulse after a MuJoCo step (court plane z = 0)."""

    def __init__(self, model: mujoco.MjModel, config: BallPhysicsConfig) -> None:
        self._config = config
        joint_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, BALL_JOINT)
        if joint_id < 0:
            raise KeyError(f"model has no ball joint {BALL_JOINT!r}")
        self._qadr = int(model.jnt_qposadr[joint_id])
        self._dadr = int(model.jnt_dofadr[joint_id])

    def apply(self, data: mujoco.MjData) -> np.ndarray | None:
        """Bounce the ball if it went below its radius moving down; returns the contact point or None."""
        q, d = self._qadr, self._dadr
        r = self._config.radius_m
        z, vz = float(data.qpos[q + 2]), float(data.qvel[d + 2])
        if z >= r or vz >= 0.0:
            return None
        v_after = bounce_velocity(data.qvel[d : d + 3], self._config.model)
        # Reflect the penetration with the restitution, as if the bounce had happened in-step.
        data.qpos[q + 2] = r + self._config.model.restitution * (r - z)
        data.qvel[d : d + 3] = v_after
        data.qvel[d + 3 : d + 6] = 0.0
        return np.array([data.qpos[q], data.qpos[q + 1], 0.0])
