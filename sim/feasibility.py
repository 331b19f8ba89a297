"""Dynamic feasibility of the G1's whole-body motion: centroidal dynamics, ZMP and a fall criterion.

From the whole-body configuration (floating base, legs, waist, arms and the 0.3 kg racket) Pinocchio
gives the centre of mass c, its acceleration c_dd = hg_dot.linear / m and the rate of the centroidal
angular momentum L_dot (``pin.computeCentroidalMomentumTimeVariation``). With gravity g along -z and
flat ground at z = 0, the contact wrench must balance [m (c_dd + g e_z); L_dot]; its centre of pressure,
the zero-moment point (Vukobratovic & Borovac 2004, "Zero-moment point -- thirty five years of its
life", Int. J. Humanoid Robotics 1(1)), is

    p_x = c_x - (c_z m c_dd_x + L_dot_y) / (m (c_dd_z + g))
    p_y = c_y - (c_z m c_dd_y - L_dot_x) / (m (c_dd_z + g))

A statically held pose has p = c_xy; a constant horizontal CoM acceleration a with no angular momentum
change gives p = c_xy - c_z a_xy / g (tests/test_feasibility.py). Unilateral contact forces can only
put p inside the support polygon (the convex hull of the planted feet's contact points): a ZMP that
stays outside it (beyond a documented margin) for longer than a documented time means the real robot
would be rotating about the polygon's edge, i.e. falling.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from pipeline.frames import GRAVITY_MPS2
from pipeline.kinematics.g1 import G1Kinematics

RACKET_PARENT_BODY = "right_wrist_yaw_link"


class FeasibilityError(ValueError):
    """Bad input to the feasibility check: wrong shapes, non-finite values, time going backwards."""


@dataclass(frozen=True, kw_only=True)
class FootGeometry:
    """The G1's sole in its ``<side>_ankle_roll_link`` frame (x forward, z up; Unitree's g1_29dof.xml).

    Unitree's MJCF gives each foot four contact spheres (radius 5 mm) at x = -0.05 (heel, y = +/-0.025)
    and x = 0.12 (toe, y = +/-0.03), z = -0.03: those points span the support polygon in MuJoCo.

    heel_x_m, toe_x_m: sole extent along the foot [m]
    heel_half_width_m, toe_half_width_m: half widths at heel and toe [m]
    sole_depth_m: ankle-roll origin above the ground with the foot flat (sphere centre 0.03 + radius 0.005) [m]
    """

    heel_x_m: float = -0.05
    toe_x_m: float = 0.12
    heel_half_width_m: float = 0.025
    toe_half_width_m: float = 0.03
    sole_depth_m: float = 0.035

    @property
    def p_ankle_sole_centre(self) -> np.ndarray:
        """Centre of the sole on the ground in the ankle frame (3,) [m]: the foot's nominal ZMP."""
        return np.array([0.5 * (self.heel_x_m + self.toe_x_m), 0.0, -self.sole_depth_m])

    def contact_points_ankle(self) -> np.ndarray:
        """The four sole corners in the ankle frame (4, 3) [m], counter-clockwise seen from above."""
        z = -self.sole_depth_m
        return np.array([
            [self.heel_x_m, -self.heel_half_width_m, z], [self.toe_x_m, -self.toe_half_width_m, z],
            [self.toe_x_m, self.toe_half_width_m, z], [self.heel_x_m, self.heel_half_width_m, z],
        ])  # fmt: skip

    def contact_points_world(self, T_world_ankle: np.ndarray) -> np.ndarray:
        """The sole corners in the world (4, 3) [m] for an ankle pose (4, 4)."""
        pts = self.contact_points_ankle()
        return pts @ T_world_ankle[:3, :3].T + T_world_ankle[:3, 3]


# --- planar convex polygons ---------------------------------------------------------------------------
def convex_hull(points_xy: np.ndarray) -> np.ndarray:
    """Convex hull (k, 2), counter-clockwise, of planar points (n, 2) (Andrew's monotone chain)."""
    pts = np.unique(np.asarray(points_xy, dtype=float).reshape(-1, 2), axis=0)
    if len(pts) < 3:
        return pts

    def cross(o, a, b) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[np.ndarray] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[np.ndarray] = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


_EDGE_CACHE: dict[int, tuple[np.ndarray, list]] = {}  # id -> (read-only polygon, its edges); the entry holds the array


def _edges(hull_xy: np.ndarray) -> list[tuple[float, ...]]:
    """(ax, ay, ex, ey, length, nx, ny, e2) of each edge a -> b of a polygon (k, 2) as Python floats: start, edge
    vector, length, outward unit normal (right of a CCW edge) and squared length. The polygons here have <= 8
    vertices: scalar arithmetic beats numpy's per-call overhead. A read-only polygon's edges are kept (the gait and
    the fall monitor query their cached support polygons every step)."""
    hit = _EDGE_CACHE.get(id(hull_xy))
    if hit is not None and hit[0] is hull_xy:
        return hit[1]
    pts = hull_xy.tolist()
    n = len(pts)
    edges = []
    for i in range(n):
        ax, ay = pts[i]
        ex, ey = pts[(i + 1) % n][0] - ax, pts[(i + 1) % n][1] - ay
        length = math.sqrt(ex * ex + ey * ey)
        nx, ny = (ey / length, -ex / length) if length > 0.0 else (0.0, 0.0)
        edges.append((ax, ay, ex, ey, length, nx, ny, ex * ex + ey * ey))
    if isinstance(hull_xy, np.ndarray) and not hull_xy.flags.writeable:
        if len(_EDGE_CACHE) >= 8:
            _EDGE_CACHE.clear()
        _EDGE_CACHE[id(hull_xy)] = (hull_xy, edges)
    return edges


def signed_distance_to_polygon(p_xy: np.ndarray, hull_xy: np.ndarray) -> float:
    """Signed distance [m] of a point to a convex CCW polygon: negative inside, positive outside."""
    px, py = float(p_xy[0]), float(p_xy[1])
    if not (math.isfinite(px) and math.isfinite(py)):
        return math.nan
    if len(hull_xy) < 3:
        if len(hull_xy) == 0:
            return math.inf
        return float(np.min(np.linalg.norm(hull_xy - np.array([px, py]), axis=1)))
    edges = _edges(hull_xy)
    inside = -math.inf
    for ax, ay, _, _, _, nx, ny, _ in edges:
        inside = max(inside, (px - ax) * nx + (py - ay) * ny)  # along the outward normal
    if inside <= 0.0:
        return inside
    best = math.inf
    for ax, ay, ex, ey, length, _, _, _ in edges:
        s = min(max(((px - ax) * ex + (py - ay) * ey) / (length * length), 0.0), 1.0)
        dx, dy = ax + s * ex - px, ay + s * ey - py
        best = min(best, math.sqrt(dx * dx + dy * dy))
    return best


def project_to_polygon(p_xy: np.ndarray, hull_xy: np.ndarray) -> np.ndarray:
    """The point itself if inside the convex CCW polygon, else its nearest point on the boundary (2,)."""
    p = np.array(p_xy[:2], dtype=float)
    if signed_distance_to_polygon(p, hull_xy) <= 0.0:
        return p
    px, py = float(p[0]), float(p[1])
    best, closest = math.inf, (px, py)
    for ax, ay, ex, ey, _, _, _, e2 in _edges(hull_xy):
        s = 0.0 if e2 == 0.0 else min(max(((px - ax) * ex + (py - ay) * ey) / e2, 0.0), 1.0)
        cx, cy = ax + s * ex, ay + s * ey
        d = math.sqrt((cx - px) * (cx - px) + (cy - py) * (cy - py))
        if d < best:
            best, closest = d, (cx, cy)
    return np.array(closest)


def shrink_polygon(hull_xy: np.ndarray, margin_m: float) -> np.ndarray:
    """A convex CCW polygon moved towards its centroid so its edges lie ``margin_m`` further in (approx.)."""
    centre = hull_xy.mean(axis=0)
    radius = np.linalg.norm(hull_xy - centre, axis=1, keepdims=True)
    return centre + (hull_xy - centre) * np.clip(1.0 - margin_m / np.maximum(radius, 1e-9), 0.0, 1.0)


def zmp_from_centroidal(p_com: np.ndarray, a_com: np.ndarray, dL_com: np.ndarray, mass_kg: float,
                        gravity_mps2: float = GRAVITY_MPS2) -> np.ndarray:  # fmt: skip
    """ZMP on the ground z = 0 (2,) [m] from the CoM (3,) [m], its acceleration (3,) [m/s^2] and the rate of
    angular momentum about the CoM (3,) [N m]; see the module docstring for the derivation."""
    cx, cy, cz = (float(x) for x in p_com[:3])  # floats: numpy scalars cost more than the arithmetic
    ax, ay, az = (float(x) for x in a_com[:3])
    lx, ly = float(dL_com[0]), float(dL_com[1])
    fz = mass_kg * (az + gravity_mps2)
    if fz <= 1e-6 * mass_kg:
        return np.array([math.nan, math.nan])  # no ground reaction: the robot would be airborne
    px = cx - (cz * mass_kg * ax + ly) / fz
    py = cy - (cz * mass_kg * ay - lx) / fz
    return np.array([px, py])


@dataclass(frozen=True, kw_only=True)
class FeasibilityConfig:
    """Fall criterion and the racket's inertia.

    zmp_margin_m: the ZMP may lie this far outside the support polygon without counting as outside [m]:
        Unitree's contact spheres (radius 5 mm) and the rubber sole reach beyond the sphere centres that span
        the polygon, and the finite-difference accelerations carry a few mm of noise (default 0.01)
    max_outside_s: a ZMP outside for longer than this is a fall [s]. With the support's edge as pivot, the
        CoM tips away as an inverted pendulum of time constant sqrt(z_com / g) = 0.27 s (z_com 0.71 m); after
        0.1 s the tipping rate has grown by cosh(0.37) - 1 = 7 % of what a stepping correction of SONIC's
        0.3-0.4 s step can still absorb, after 0.2 s by 30 % (default 0.1, about a third of that time constant)
    racket_mass_kg: racket mass [kg] (sim/racket.py's RacketConfig: handle 0.10 + frame 0.15 + strings 0.05)
    p_wrist_racket_com_m: racket CoM in the right_wrist_yaw_link frame [m] (that config: the handle's centre
        at x = 0.12 and the head's at 0.44, mass-weighted)
    racket_inertia_kgm2: principal inertia of the racket about its CoM (x along the handle) [kg m^2]
        (a 0.3 kg, 0.68 m racket: about 0.015 about the swing axes, ITF racket swingweight tables give
        0.030 about the butt-end axis 10 cm in, i.e. 0.013-0.016 about the CoM; 0.001 about the handle)
    gravity_mps2: gravity [m/s^2]
    """

    zmp_margin_m: float = 0.01
    max_outside_s: float = 0.1
    racket_mass_kg: float = 0.30
    p_wrist_racket_com_m: tuple[float, float, float] = (0.333, 0.0, 0.0)
    racket_inertia_kgm2: tuple[float, float, float] = (0.001, 0.015, 0.014)
    gravity_mps2: float = GRAVITY_MPS2


class FeasibilityState(NamedTuple):
    """One step of the feasibility check.

    t_s: time [s]
    p_world_com: centre of mass (3,) [m]
    a_world_com: CoM acceleration (3,) [m/s^2]
    dL_com: rate of angular momentum about the CoM, world axes (3,) [N m]
    p_world_zmp: ZMP on the ground (2,) [m] (nan when airborne)
    support_hull: support polygon (k, 2) [m], CCW
    zmp_distance_m: signed distance of the ZMP to the polygon [m] (negative: inside, its margin)
    outside_s: how long the ZMP has been outside (beyond the margin) [s]
    fell: the fall criterion has fired (latched)
    """

    t_s: float
    p_world_com: np.ndarray
    a_world_com: np.ndarray
    dL_com: np.ndarray
    p_world_zmp: np.ndarray
    support_hull: np.ndarray
    zmp_distance_m: float
    outside_s: float
    fell: bool


def whole_body_model(kin: G1Kinematics, config: FeasibilityConfig = FeasibilityConfig()) -> pin.Model:
    """A copy of the G1's floating-base Pinocchio model with the racket's inertia added to the right wrist."""
    model = pin.Model(kin.model)
    frame = model.frames[model.getFrameId(RACKET_PARENT_BODY)]
    inertia = pin.Inertia(config.racket_mass_kg, np.zeros(3), np.diag(config.racket_inertia_kgm2))
    placement = frame.placement * pin.SE3(np.eye(3), np.asarray(config.p_wrist_racket_com_m, dtype=float))
    model.appendBodyToJoint(frame.parentJoint, inertia, placement)
    return model


def pinocchio_configuration(kin: G1Kinematics, T_world_pelvis: np.ndarray, q_joints: np.ndarray) -> np.ndarray:
    """Floating-base Pinocchio configuration (36,): pelvis position, quaternion xyzw, then the 29 joints."""
    q = kin.to_pinocchio_q(q_joints)
    q[:3] = T_world_pelvis[:3, 3]
    q[3:7] = pin.Quaternion(np.asarray(T_world_pelvis[:3, :3], dtype=float)).coeffs()  # x, y, z, w
    return q


class FeasibilityMonitor:
    """Follows the whole-body motion step by step and latches a fall when the ZMP leaves the support.

    Velocities and accelerations come from finite differences of successive configurations
    (``pin.difference``; the acceleration of step k uses steps k-2, k-1, k), unless given.
    """

    def __init__(self, kin: G1Kinematics, config: FeasibilityConfig | None = None,
                 foot: FootGeometry | None = None) -> None:  # fmt: skip
        self.config = config or FeasibilityConfig()
        self.foot = foot or FootGeometry()
        self.kin = kin
        self.model = whole_body_model(kin, self.config)
        self.data = self.model.createData()
        self.mass_kg = float(pin.computeTotalMass(self.model))
        self._hull_key: bytes | None = None
        self._zeros_v = np.zeros(self.model.nv)
        self._zeros_v.flags.writeable = False
        self._hull = np.zeros((0, 2))
        self.reset()

    def reset(self) -> None:
        self._q_prev: np.ndarray | None = None
        self._v_prev: np.ndarray | None = None
        self._outside_s = 0.0
        self._t_prev: float | None = None
        self.fell = False
        self.fall_time_s: float | None = None

    def _support_polygon(self, T_world_planted_feet: Sequence[np.ndarray]) -> np.ndarray:
        """Convex hull of the planted soles; the last one is kept while the same feet stay planted (a stance foot
        does not move between touchdown and lift-off: the hull is recomputed only when a pose's bytes change)."""
        feet = [np.asarray(Tf, dtype=float) for Tf in T_world_planted_feet]
        key = b"".join(T.tobytes() for T in feet)
        if key == self._hull_key:
            return self._hull
        if not feet:
            hull = np.zeros((0, 2))
        else:
            pts = np.concatenate([self.foot.contact_points_world(T) for T in feet])
            hull = convex_hull(pts[:, :2])
        hull.flags.writeable = False  # shared by the states that report it
        self._hull_key, self._hull = key, hull
        return hull

    def centroidal(self, q_pin: np.ndarray, v: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """CoM (3,), CoM acceleration (3,) and rate of angular momentum about the CoM (3,) for q, v, a."""
        pin.computeCentroidalMomentumTimeVariation(self.model, self.data, q_pin, v, a)
        dhg = self.data.dhg
        return self.data.com[0].copy(), np.asarray(dhg.linear) / self.mass_kg, np.asarray(dhg.angular).copy()

    def update(self, t_s: float, T_world_pelvis: np.ndarray, q_joints: np.ndarray,
               T_world_planted_feet: Sequence[np.ndarray]) -> FeasibilityState:  # fmt: skip
        """Add one configuration; ``T_world_planted_feet``: ankle-roll poses (4, 4) of the feet on the ground."""
        T = np.asarray(T_world_pelvis, dtype=float)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise FeasibilityError(f"T_world_pelvis must be a finite (4, 4) transform, got shape {T.shape}")
        if self._t_prev is not None and t_s <= self._t_prev:
            raise FeasibilityError(f"time must increase: got {t_s} after {self._t_prev}")
        q = pinocchio_configuration(self.kin, T, np.asarray(q_joints, dtype=float))
        v = a = self._zeros_v  # read only below
        if self._q_prev is not None:
            dt = t_s - self._t_prev
            v = pin.difference(self.model, self._q_prev, q) / dt
            if self._v_prev is not None:
                a = (v - self._v_prev) / dt
            self._v_prev = v
        self._q_prev = q
        return self.evaluate(t_s, q, v, a, T_world_planted_feet)

    def evaluate(self, t_s: float, q_pin: np.ndarray, v: np.ndarray, a: np.ndarray,
                 T_world_planted_feet: Sequence[np.ndarray]) -> FeasibilityState:  # fmt: skip
        """One step from an explicit Pinocchio state (q, v, a), e.g. an analytic trajectory."""
        c, a_com, dL = self.centroidal(q_pin, v, a)
        zmp = zmp_from_centroidal(c, a_com, dL, self.mass_kg, self.config.gravity_mps2)
        hull = self._support_polygon(T_world_planted_feet)
        dist = math.inf if not np.isfinite(zmp).all() else signed_distance_to_polygon(zmp, hull)
        dt = 0.0 if self._t_prev is None else t_s - self._t_prev
        self._t_prev = t_s
        if dist > self.config.zmp_margin_m:
            self._outside_s += dt
        else:
            self._outside_s = 0.0
        if not self.fell and self._outside_s > self.config.max_outside_s:
            self.fell = True
            self.fall_time_s = t_s
        return FeasibilityState(t_s, c, a_com, dL, zmp, hull, dist, self._outside_s, self.fell)
