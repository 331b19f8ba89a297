"""Last line of defence before SONIC: clamp planner messages to safe ranges or replace them by a hold."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pipeline.sonic.protocol import PLANNER_OPTIONAL_FIELDS, PlannerMessage

# SONIC's own defaults when no VR stream is active (deploy input_interface.hpp): the ready
# posture of the three VR points in the pelvis frame, left wrist / right wrist / head.
READY_VR_POSITION = (0.0903, 0.1615, -0.2411, 0.1280, -0.1522, -0.2461, 0.0241, -0.0081, 0.4028)
_READY_QUATS = np.array(
    [[0.7295, 0.3145, 0.5533, -0.2506], [0.7320, -0.2639, 0.5395, 0.3217], [0.9991, 0.011, 0.0402, -0.0002]]
)
READY_VR_ORIENTATION = tuple((_READY_QUATS / np.linalg.norm(_READY_QUATS, axis=1, keepdims=True)).ravel())
READY_VR_COMPLIANCE = (0.5, 0.5, 0.0)
IDLE_MODE = 0
SPEED_DEFAULT = -1.0  # SONIC: the mode's default speed
HEIGHT_DEFAULT = -1.0  # SONIC: its default height (0.78874 m)


@dataclass(frozen=True, kw_only=True)
class SafetyLimits:
    """Envelope a planner message must fit in before it is streamed to SONIC.

    allowed_modes: locomotion modes we may send; anything else is replaced by the hold [-]
    max_speed_mps_by_mode: (mode, max speed [m/s]) pairs; SONIC's bands are slow walk <= 0.8,
        walk <= 2.5, run <= 7.5
    max_speed_mps: overall speed cap, applied after the per-mode cap [m/s]
    min_height_m, max_height_m: allowed pelvis height; -1 (SONIC default) always passes [m]
    wrist_box_lo_m, wrist_box_hi_m: box for both wrist points, pelvis frame xyz [m]
    head_box_lo_m, head_box_hi_m: box for the head (torso + 0.35 m) point, pelvis frame xyz [m]
    compliance_min, compliance_max: VR compliance range (SONIC's keyboard range is 0-0.5) [-]
    max_abs_joint_rad: bound on upper-body and hand joint targets [rad]
    max_abs_joint_velocity_radps: bound on upper-body joint velocity targets [rad/s]
    quat_norm_tolerance: |norm - 1| above this counts as a clamp (the quaternion is normalised) [-]
    min_quat_norm: below this a quaternion is malformed and the message is held [-]
    direction_tolerance: change of a direction vector above this counts as a clamp [-]
    """

    allowed_modes: tuple[int, ...] = (0, 1, 2, 3)
    max_speed_mps_by_mode: tuple[tuple[int, float], ...] = ((1, 0.8), (2, 2.5), (3, 7.5))
    max_speed_mps: float = 4.0
    min_height_m: float = 0.5
    max_height_m: float = 0.85
    wrist_box_lo_m: tuple[float, float, float] = (-0.3, -0.9, -0.6)
    wrist_box_hi_m: tuple[float, float, float] = (0.9, 0.9, 0.9)
    head_box_lo_m: tuple[float, float, float] = (-0.3, -0.3, 0.2)
    head_box_hi_m: tuple[float, float, float] = (0.4, 0.3, 0.6)
    compliance_min: float = 0.0
    compliance_max: float = 0.5
    max_abs_joint_rad: float = 3.2
    max_abs_joint_velocity_radps: float = 30.0
    quat_norm_tolerance: float = 1e-3
    min_quat_norm: float = 0.5
    direction_tolerance: float = 1e-4

    def __post_init__(self) -> None:
        if not self.min_height_m < self.max_height_m:
            raise ValueError(f"min_height_m {self.min_height_m} must be < max_height_m {self.max_height_m}")
        for lo, hi, name in (
            (self.wrist_box_lo_m, self.wrist_box_hi_m, "wrist box"),
            (self.head_box_lo_m, self.head_box_hi_m, "head box"),
        ):
            if len(lo) != 3 or len(hi) != 3 or not all(a < b for a, b in zip(lo, hi)):
                raise ValueError(f"{name} needs lo < hi on each of x, y, z, got {lo} / {hi}")

    def speed_cap_mps(self, mode: int) -> float:
        """Max speed for a mode [m/s] (the overall cap when the mode has no entry)."""
        per_mode = dict(self.max_speed_mps_by_mode).get(mode, self.max_speed_mps)
        return min(per_mode, self.max_speed_mps)


@dataclass(frozen=True, kw_only=True)
class SafetyReport:
    """What clamp_planner did: held (replaced by the hold), clamped field names, reasons."""

    held: bool = False
    clamped_fields: tuple[str, ...] = ()
    reasons: tuple[str, ...] = ()

    @property
    def clamped(self) -> bool:
        return bool(self.clamped_fields)

    @property
    def ok(self) -> bool:
        """The message went through unchanged."""
        return not self.held and not self.clamped_fields


def _f32(value: float) -> float:
    return float(np.float32(value))


def _planar_unit(v: np.ndarray) -> np.ndarray | None:
    n = float(np.hypot(v[0], v[1]))
    if not np.isfinite(n) or n < 1e-6:
        return None
    return np.array([v[0] / n, v[1] / n, 0.0])


def safe_hold_message(
    facing_world: np.ndarray | tuple[float, float, float] = (1.0, 0.0, 0.0),
    *,
    height_m: float = HEIGHT_DEFAULT,
    vr_position: tuple[float, ...] | None = READY_VR_POSITION,
    vr_orientation: tuple[float, ...] | None = READY_VR_ORIENTATION,
    vr_compliance: tuple[float, ...] | None = READY_VR_COMPLIANCE,
) -> PlannerMessage:
    """IDLE, zero movement, the given (current) facing, default speed and height, ready posture.

    facing_world: direction to keep facing, in the frame the planner messages use (our world
    frame unless a planner yaw offset is configured); a degenerate one falls back to +x.
    """
    facing = _planar_unit(np.asarray(facing_world, dtype=float).reshape(-1)[:3])
    if facing is None:
        facing = np.array([1.0, 0.0, 0.0])
    return PlannerMessage(
        mode=IDLE_MODE,
        movement=np.zeros(3),
        facing=facing,
        speed=SPEED_DEFAULT,
        height=height_m,
        vr_position=None if vr_position is None else np.asarray(vr_position),
        vr_orientation=None if vr_orientation is None else np.asarray(vr_orientation),
        vr_compliance=None if vr_compliance is None else np.asarray(vr_compliance),
    )


def _malformed_reasons(msg: PlannerMessage, limits: SafetyLimits) -> list[str]:
    reasons = [f"non-finite {name}" for name, arr in msg.arrays().items() if not np.all(np.isfinite(arr))]
    for name in ("speed", "height"):
        if not np.isfinite(getattr(msg, name)):
            reasons.append(f"non-finite {name}")
    if msg.mode not in limits.allowed_modes:
        reasons.append(f"mode {msg.mode} not in allowed modes {limits.allowed_modes}")
    if not reasons:
        if _planar_unit(msg.facing) is None:
            reasons.append("facing has no planar direction")
        if msg.vr_position is None and (msg.vr_orientation is not None or msg.vr_compliance is not None):
            reasons.append("vr_orientation/vr_compliance without vr_position")
        if msg.vr_orientation is not None:
            norms = np.linalg.norm(msg.vr_orientation.reshape(3, 4).astype(float), axis=1)
            if np.any(norms < limits.min_quat_norm):
                reasons.append(f"vr_orientation has a degenerate quaternion (norms {np.round(norms, 3)})")
    return reasons


def clamp_planner(
    msg: PlannerMessage, limits: SafetyLimits, hold: PlannerMessage
) -> tuple[PlannerMessage, SafetyReport]:
    """Fit ``msg`` into ``limits``.

    Finite but out-of-range values are clamped (and named in the report); any non-finite value,
    disallowed mode or malformed field replaces the whole message by ``hold``.
    """
    reasons = _malformed_reasons(msg, limits)
    if reasons:
        return hold, SafetyReport(held=True, reasons=tuple(reasons))

    changes: dict[str, object] = {}
    notes: list[str] = []

    facing = _planar_unit(msg.facing)
    if np.max(np.abs(facing - msg.facing)) > limits.direction_tolerance:
        changes["facing"] = facing
        notes.append("facing projected to a planar unit vector")
    movement = msg.movement.astype(float)
    planar = _planar_unit(movement)
    if planar is None:
        planar = np.zeros(3)
    if np.max(np.abs(planar - movement)) > limits.direction_tolerance:
        changes["movement"] = planar
        notes.append("movement projected to a planar unit (or zero) vector")

    if msg.speed != SPEED_DEFAULT:
        cap = _f32(limits.speed_cap_mps(msg.mode))
        speed = min(max(msg.speed, 0.0), cap)
        if speed != msg.speed:
            changes["speed"] = speed
            notes.append(f"speed {msg.speed:.3f} clamped to [0, {cap:.3f}] m/s")
    if msg.height != HEIGHT_DEFAULT:
        height = min(max(msg.height, _f32(limits.min_height_m)), _f32(limits.max_height_m))
        if height != msg.height:
            changes["height"] = height
            notes.append(f"height {msg.height:.3f} clamped to [{limits.min_height_m}, {limits.max_height_m}] m")

    if msg.vr_position is not None:
        # Compare in float32, the precision the message holds, so a value on the bound passes.
        p = msg.vr_position.reshape(3, 3)
        lo = np.array([limits.wrist_box_lo_m, limits.wrist_box_lo_m, limits.head_box_lo_m], dtype=np.float32)
        hi = np.array([limits.wrist_box_hi_m, limits.wrist_box_hi_m, limits.head_box_hi_m], dtype=np.float32)
        clipped = np.clip(p, lo, hi)
        if np.any(clipped != p):
            changes["vr_position"] = clipped.ravel()
            outside = [n for n, row in zip(("left wrist", "right wrist", "head"), clipped != p) if row.any()]
            notes.append(f"vr_position clamped to workspace box ({', '.join(outside)})")
    if msg.vr_orientation is not None:
        q = msg.vr_orientation.astype(float).reshape(3, 4)
        norms = np.linalg.norm(q, axis=1, keepdims=True)
        if np.any(np.abs(norms - 1.0) > limits.quat_norm_tolerance):
            changes["vr_orientation"] = (q / norms).ravel()
            notes.append("vr_orientation normalised to unit quaternions")
    if msg.vr_compliance is not None:
        c = msg.vr_compliance
        clipped = np.clip(c, np.float32(limits.compliance_min), np.float32(limits.compliance_max))
        if np.any(clipped != c):
            changes["vr_compliance"] = clipped
            notes.append(f"vr_compliance clamped to [{limits.compliance_min}, {limits.compliance_max}]")

    for name, _ in PLANNER_OPTIONAL_FIELDS:
        if name.startswith("vr_"):
            continue
        value = getattr(msg, name)
        if value is None:
            continue
        bound = limits.max_abs_joint_velocity_radps if name.endswith("velocity") else limits.max_abs_joint_rad
        v = value
        clipped = np.clip(v, -np.float32(bound), np.float32(bound))
        if np.any(clipped != v):
            changes[name] = clipped
            notes.append(f"{name} clamped to +/-{bound}")

    if not changes:
        return msg, SafetyReport()
    return replace(msg, **changes), SafetyReport(clamped_fields=tuple(changes), reasons=tuple(notes))
