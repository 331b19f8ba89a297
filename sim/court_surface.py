"""Court surfaces of the simulator: hard, clay and grass profiles, per-launch draws, and the ball-court impact.

The simulator's own numbers (nothing here comes from, or goes to, pipeline/estimation): a
surface is a normal restitution e and a sliding friction mu (plus a tangential restitution
e_t, 0 = Brody's roll-at-end). A :class:`CourtProfile` is a range of e and of mu; every launch
draws its surface uniformly inside the range from a stream that depends on (seed, index) only
(:func:`draw_surface`), so paired runs of two configurations see the same courts.

Impact (:func:`court_bounce`): a rigid ball (mass m, radius r, moment of inertia I) hits the
plane z = 0 with an instantaneous impulse at the contact point (Brody 1984, "That's how the
ball bounces", Phys. Teach. 22:494; Cross 2002, "Grip-slip behavior of a bouncing ball",
Am. J. Phys. 70:1093; Cross 2005, "Bounce of a spinning ball near normal incidence",
Am. J. Phys. 73:914). Normal impulse J_n = m (1 + e) |v_z|. The contact point slides with
u = v_t + omega x (-r z) (tangential part); stopping it (or reversing it to -e_t u) takes the
tangential impulse J_grip = m |u| (1 + e_t) / (1 + m r^2 / I). If mu J_n >= J_grip the ball
grips (J_t = J_grip: it leaves rolling, v_t = r omega for e_t = 0), otherwise it slides
throughout (J_t = mu J_n). J_t opposes u, acts at the contact point and so changes the spin
by (-r z) x J_t / I. Angular momentum about the contact point is conserved in either case.
A topspin ball (contact point moving backwards) needs less friction to grip and keeps more
horizontal speed than a flat one; a slice (backspin) ball loses more.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


class CourtSurfaceError(ValueError):
    """Unknown court profile, or surface parameters outside their physical range."""


@dataclass(frozen=True, kw_only=True)
class CourtSurface:
    """One court's bounce parameters.

    restitution: normal coefficient of restitution e, v_z+ = -e v_z- [-], (0, 1)
    sliding_friction: Coulomb friction mu of the ball sliding on the court [-], [0, 2]
    tangential_restitution: e_t of a gripping ball, u+ = -e_t u- at the contact point [-], [0, 1);
        0 is Brody's model (the ball leaves rolling); Cross (2002) measured small positive
        values (over-spin) for tennis balls at low incidence angles
    """

    restitution: float
    sliding_friction: float
    tangential_restitution: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 < self.restitution < 1.0:
            raise CourtSurfaceError(f"restitution must lie in (0, 1), got {self.restitution}")
        if not 0.0 <= self.sliding_friction <= 2.0:
            raise CourtSurfaceError(f"sliding_friction must lie in [0, 2], got {self.sliding_friction}")
        if not 0.0 <= self.tangential_restitution < 1.0:
            raise CourtSurfaceError(f"tangential_restitution must lie in [0, 1), got {self.tangential_restitution}")

    def to_dict(self) -> dict:
        return {"restitution": self.restitution, "sliding_friction": self.sliding_friction,
                "tangential_restitution": self.tangential_restitution}  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class CourtProfile:
    """A court type: uniform ranges of e and mu that launches draw from.

    name: "hard", "clay" or "grass"
    restitution: (low, high) normal restitution [-]
    sliding_friction: (low, high) sliding friction [-]
    """

    name: str
    restitution: tuple[float, float]
    sliding_friction: tuple[float, float]

    def __post_init__(self) -> None:
        for field_name in ("restitution", "sliding_friction"):
            lo, hi = getattr(self, field_name)
            if lo > hi:
                raise CourtSurfaceError(f"{self.name}: {field_name} range must be (low, high), got {(lo, hi)}")
        # Validates both ends.
        CourtSurface(restitution=self.restitution[0], sliding_friction=self.sliding_friction[0])
        CourtSurface(restitution=self.restitution[1], sliding_friction=self.sliding_friction[1])

    @property
    def nominal(self) -> CourtSurface:
        """The middle of the ranges."""
        return CourtSurface(restitution=0.5 * sum(self.restitution), sliding_friction=0.5 * sum(self.sliding_friction))


# Ranges inside the bands of issue #17 (mu 0.4-0.9, e 0.73-0.81 for an ITF ball; ITF drop test from
# 254 cm: rebound 135-147 cm, e = 0.73-0.76 on concrete), ordered as the ITF court-pace
# classification orders the surfaces: its court pace rating CPR = 100 (1 - mu) + 150 (0.81 - e)
# (ITF, "ITF approved tennis balls, classified surfaces & recognised courts") rises from clay
# (slow: high friction, high bounce) over hard courts to grass (fast: low friction, low bounce);
# Brody, Cross & Lindsey, "The Physics and Technology of Tennis" (2002), ch. on court surfaces.
# The figures are representative choices inside those bands, not one court's measurement.
COURT_PROFILES: dict[str, CourtProfile] = {
    "hard": CourtProfile(name="hard", restitution=(0.74, 0.80), sliding_friction=(0.50, 0.70)),
    "clay": CourtProfile(name="clay", restitution=(0.76, 0.81), sliding_friction=(0.70, 0.90)),
    "grass": CourtProfile(name="grass", restitution=(0.73, 0.77), sliding_friction=(0.40, 0.60)),
}
DEFAULT_COURT = "hard"
_SURFACE_STREAM = 17_171  # separates the surface stream from the other per-(seed, index) streams


def court_profile(name: str) -> CourtProfile:
    """The named profile; a CourtSurfaceError lists the choices."""
    try:
        return COURT_PROFILES[name]
    except KeyError:
        raise CourtSurfaceError(f"unknown court {name!r}; choose one of {sorted(COURT_PROFILES)}") from None


def draw_surface(profile: CourtProfile | str, seed: int, index: int) -> CourtSurface:
    """The surface of launch `index` of a run with `seed`: e and mu uniform in the profile's ranges.

    Deterministic per (seed, index, profile): it does not depend on what was drawn before.
    """
    pr = court_profile(profile) if isinstance(profile, str) else profile
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, _SURFACE_STREAM, int(index)])
    u_e, u_mu = rng.random(2)
    e = pr.restitution[0] + u_e * (pr.restitution[1] - pr.restitution[0])
    mu = pr.sliding_friction[0] + u_mu * (pr.sliding_friction[1] - pr.sliding_friction[0])
    return CourtSurface(restitution=float(e), sliding_friction=float(mu))


@dataclass(frozen=True)
class CourtImpact:
    """Outcome of one ball-court impact (world frame, court normal +z).

    v_world, omega_world_radps: velocity (3,) [m/s] and spin (3,) [rad/s] after the impact
    impulse_normal_ns: J_n [N s]; impulse_tangent_ns: (2,) tangential impulse on the ball [N s]
    gripped: True when the contact point stopped sliding (rolling, or reversed by e_t) before the end
    """

    v_world: np.ndarray
    omega_world_radps: np.ndarray
    impulse_normal_ns: float
    impulse_tangent_ns: np.ndarray
    gripped: bool


def contact_point_velocity(v_world: np.ndarray, omega_world_radps: np.ndarray, radius_m: float) -> np.ndarray:
    """Tangential velocity (2,) [m/s] of the ball's lowest point: v_t + (omega x (-r z))_t."""
    v, w = np.asarray(v_world, dtype=float), np.asarray(omega_world_radps, dtype=float)
    return np.array([v[0] - radius_m * w[1], v[1] + radius_m * w[0]])


def court_bounce(v_world: np.ndarray, omega_world_radps: np.ndarray, surface: CourtSurface, *, mass_kg: float,
                 radius_m: float, inertia_kgm2: float) -> CourtImpact:  # fmt: skip
    """Rigid-body frictional impact on the court plane (see the module docstring); v_z must be < 0."""
    v = np.array(v_world, dtype=float)
    w = np.array(omega_world_radps, dtype=float)
    if v.shape != (3,) or w.shape != (3,) or not (np.all(np.isfinite(v)) and np.all(np.isfinite(w))):
        raise CourtSurfaceError(f"court_bounce needs finite 3-vectors, got v={v!r} omega={w!r}")
    if v[2] >= 0.0:
        raise CourtSurfaceError(f"court_bounce needs a ball moving down (v_z < 0), got v_z = {v[2]}")
    if mass_kg <= 0 or radius_m <= 0 or inertia_kgm2 <= 0:
        raise CourtSurfaceError(f"mass, radius and inertia must be > 0, got {mass_kg}, {radius_m}, {inertia_kgm2}")
    j_n = mass_kg * (1.0 + surface.restitution) * (-v[2])
    u = contact_point_velocity(v, w, radius_m)
    speed_u = math.hypot(u[0], u[1])
    j_t = np.zeros(2)
    gripped = True
    if speed_u > 1e-12:
        j_grip = mass_kg * speed_u * (1.0 + surface.tangential_restitution) / (1.0 + mass_kg * radius_m**2 / inertia_kgm2)
        j_slide = surface.sliding_friction * j_n
        gripped = j_slide >= j_grip
        j_t = -min(j_grip, j_slide) * u / speed_u
    v_after = v + np.array([j_t[0], j_t[1], j_n]) / mass_kg
    # Torque arm from the centre to the contact point is (0, 0, -r): (-r z) x (Jx, Jy, Jn) = (r Jy, -r Jx, 0).
    w_after = w + np.array([radius_m * j_t[1], -radius_m * j_t[0], 0.0]) / inertia_kgm2
    return CourtImpact(v_world=v_after, omega_world_radps=w_after, impulse_normal_ns=float(j_n),
                       impulse_tangent_ns=j_t, gripped=bool(gripped))  # fmt: skip
