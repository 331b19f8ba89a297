"""Interception planner (paper V-A): pick the contact crossing, place the base, check feasibility, keep plan + fallback.

Per planning cycle the planner scans the predicted crossings of the hit plane z0 in time
order and accepts the earliest one (post-bounce crossings first when ``prefer_after_bounce``)
that passes

* the temporal constraint: t_hit - now inside the reaction window [t_min, t_max];
* the incoming constraint: the ball moves towards the robot (v_x < 0);
* the workspace constraint: the base can translate and rotate into
  p_base_des = p_hit - R_z(psi_des) r_hit (paper eq. base_des) in the time left
  (trapezoidal profiles, base_motion.py), and the contact lies inside the right arm's
  reachable region (an injected, Pinocchio-derived ReachRegion) measured from the pelvis
  pose the base actually reaches; when the base arrives short, the arm may still cover it.

Desired yaw rule: swing along the bisector of the reversed incoming ball direction and the
return direction (the mirror direction a flat racket face needs when e_A ~ k_t): the stroke
turns the racket about the waist, so the base heading is the bisector less the angle of the
stroke tangent z x r_hit from the heading; clipped to a band of +/- yaw_band_rad around
facing the net (+x). Base height: the pelvis drops below its
nominal height so the template's contact height matches a low hit plane, down to a minimum.

Hysteresis: the crossing matching the current plan (same side of the bounce, t_hit within
match_time_tolerance_s) is re-evaluated first; the plan is replaced only when that crossing
moved by more than replan thresholds, and another crossing is taken only when the current
one became infeasible. The most recent valid plan serves as the fallback for a short while.
"""
from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from pipeline.court import Court
from pipeline.frames import rot_z, wrap_angle
from pipeline.planning.base_motion import BaseMotionLimits, BasePose, check_base_motion, predict_pursuit, reachable_pose
from pipeline.planning.impact import ImpactConfig, ImpactModelError, plan_return_slowest, racket_orientation
from pipeline.planning.plan import CrossingLike, InterceptPlan, NoPlan, Plan, Pursuit, ReachRegion, SwingPhase
from pipeline.robot import CONTACT_ARM_POSTURE, CONTACT_TEMPLATE_M, NOMINAL_PELVIS_HEIGHT_M, RACKET_CENTRE_IN_WRIST_M

log = logging.getLogger(__name__)

# Re-exported for the modules that imported them from here (sim.executor reads the contact posture).
__all__ = [
    "CONTACT_ARM_POSTURE", "CONTACT_TEMPLATE_M", "NOMINAL_PELVIS_HEIGHT_M", "RACKET_CENTRE_IN_WRIST_M", "CrossingLike",
    "InterceptPlan", "InterceptPlanner", "NoPlan", "PlannerConfig", "ReachRegion", "base_placement",
    "contact_template_from_kinematics", "desired_yaw", "provisional_pursuit",
]  # fmt: skip


def contact_template_from_kinematics(
    kinematics, q_joints: np.ndarray, p_wrist_contact_m=RACKET_CENTRE_IN_WRIST_M, wrist_frame: str = "right_wrist_yaw_link"
) -> np.ndarray:
    """Contact point (3,) in the pelvis frame for a joint vector, from ``kinematics.frame_pose`` (G1Kinematics)."""
    T_pelvis_wrist = np.asarray(kinematics.frame_pose(q_joints, wrist_frame))
    return T_pelvis_wrist[:3, :3] @ np.asarray(p_wrist_contact_m, dtype=float) + T_pelvis_wrist[:3, 3]


@dataclass(frozen=True, kw_only=True)
class PlannerConfig:
    """Interception planner parameters.

    The preferred hitting height is the hit plane z0 (PredictionConfig.hit_height_m), handed to
    InterceptPlanner.update; the base velocity is measured once by the core and handed in too.

    reaction_window_s: (t_min, t_max) for t_hit - now of a new candidate, 0 <= t_min < t_max [s]; the export
        gate lets a track through from keep_min_lead_s to t_max (the leads this planner can still use)
    keep_min_lead_s: t_min for the crossing of the current plan (lets a committed swing keep refining),
        in [0, t_min] [s]
    preposition_laterally: while the export gate still holds a far, depth-noisy track back, step the base
        sideways to where the predicted contact needs it (provisional_pursuit) [-]
    r_hit_m: contact template r_hit, contact point from the pelvis in the heading frame (3,) [m]
    nominal_pelvis_height_m / min_pelvis_height_m: standing and lowest allowed pelvis height,
        0 < min <= nominal [m]
    net_yaw_rad: heading that faces the net [rad]; yaw_band_rad: allowed deviation from it, >= 0 [rad]
    prefer_after_bounce: try post-bounce crossings before pre-bounce ones [-]
    allow_pre_bounce: consider pre-bounce (volley) crossings at all [-]
    base_court_margin_m: the base target must lie in the robot's half widened by this, >= 0 [m]
    replan_position_m / replan_time_s: a matched crossing replaces the plan only beyond these [m, s]
    match_time_tolerance_s: a crossing within this of the plan's t_hit is the same contact [s]
    fallback_max_age_s: how long after the last valid cycle the fallback plan may be used [s]
    margin_cap_s: base-time margin beyond which a candidate counts as "enough time" [s]
    height_weight_s_per_m: score lost per metre away from the hit plane z0, >= 0 [s/m]
    swing_axis_m: a point of the vertical axis the stroke turns the racket about (the waist yaw), pelvis
        frame [m]: the racket moves along z x (r_hit - axis) at contact (pipeline.planning.stroke)
    arrive_tolerance_m: with an executor model on the limits, a candidate's base move is feasible when the
        model's predicted base ends within this of p_base_des at contact, >= 0 [m]
    max_contact_drop_m: with an executor that keeps its standing pelvis height (SONIC while walking), the lowest
        contact accepted, below the contact template's height there, >= 0 [m] (inf: off, the default): the wrist
        target of a lower one is beyond what the whole-body IK reaches with the stroke's racket orientation (on the
        SONIC-faithful executor a target 0.15 m lower was realised 0.17 m higher). 0.12 m was tried and not kept:
        it turned swings that miss into balls with no plan (seed 10, 11 paired trials: 2 hits -> 0; seeds 0-1,
        20 paired trials: 5 -> 4), docs/BENCHMARKS.md
    limits: base motion limits (the one copy: navigation saturates u_nav with it too; with an executor
        model attached, ExecutorModel.base_limits, the base prediction follows that model); impact: racket model
        and return target; court: court geometry
    """

    reaction_window_s: tuple[float, float] = (0.25, 1.6)
    keep_min_lead_s: float = 0.0
    preposition_laterally: bool = True
    r_hit_m: tuple[float, float, float] = CONTACT_TEMPLATE_M
    nominal_pelvis_height_m: float = NOMINAL_PELVIS_HEIGHT_M
    min_pelvis_height_m: float = 0.55
    net_yaw_rad: float = 0.0
    yaw_band_rad: float = 0.6
    prefer_after_bounce: bool = True
    allow_pre_bounce: bool = True
    base_court_margin_m: float = 3.0
    replan_position_m: float = 0.05
    replan_time_s: float = 0.02
    match_time_tolerance_s: float = 0.15
    fallback_max_age_s: float = 0.3
    margin_cap_s: float = 0.25
    height_weight_s_per_m: float = 2.0
    swing_axis_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    arrive_tolerance_m: float = 0.10
    max_contact_drop_m: float = math.inf
    limits: BaseMotionLimits = field(default_factory=BaseMotionLimits)
    impact: ImpactConfig = field(default_factory=ImpactConfig)
    court: Court = field(default_factory=Court)

    def __post_init__(self) -> None:
        t_min, t_max = self.reaction_window_s
        if not 0.0 <= t_min < t_max:
            raise ValueError(f"PlannerConfig.reaction_window_s must satisfy 0 <= t_min < t_max, got {self.reaction_window_s!r}")
        if not 0.0 <= self.keep_min_lead_s <= t_min:
            raise ValueError(f"PlannerConfig.keep_min_lead_s must lie in [0, t_min = {t_min}] s, got {self.keep_min_lead_s!r}")
        if not 0.0 < self.min_pelvis_height_m <= self.nominal_pelvis_height_m:
            raise ValueError("PlannerConfig needs 0 < min_pelvis_height_m <= nominal_pelvis_height_m")

    @property
    def export_window_s(self) -> tuple[float, float]:
        """The leads t_hit - now [s] any crossing can be planned on (the current plan's included): the export
        gate's reaction window."""
        return (self.keep_min_lead_s, self.reaction_window_s[1])


_NAN3 = np.full(3, np.nan)


def desired_yaw(p_world_hit: np.ndarray, v_world_hit: np.ndarray, config: PlannerConfig) -> float:
    """psi_des [rad]: bisector of -v_hit and the direction to the return target, within the band around the net."""
    u_in = -np.asarray(v_world_hit[:2], dtype=float)
    u_out = np.asarray(config.impact.p_world_target[:2], dtype=float) - np.asarray(p_world_hit[:2], dtype=float)
    n_in, n_out = float(np.hypot(*u_in)), float(np.hypot(*u_out))
    bisector = (u_in / n_in if n_in > 1e-9 else 0.0) + (u_out / n_out if n_out > 1e-9 else 0.0)
    if float(np.hypot(*bisector)) < 1e-6:
        bisector = u_out if n_out > 1e-9 else np.array([math.cos(config.net_yaw_rad), math.sin(config.net_yaw_rad)])
    # The stroke moves the racket along its tangent z x (r_hit - axis), which points that much left of the
    # heading: turn the base right by it, so that the swing runs along the bisector (nearly a flat swing).
    r = np.asarray(config.r_hit_m, dtype=float) - np.asarray(config.swing_axis_m, dtype=float)
    psi = math.atan2(bisector[1], bisector[0]) - math.atan2(r[0], -r[1])
    offset = float(np.clip(wrap_angle(psi - config.net_yaw_rad), -config.yaw_band_rad, config.yaw_band_rad))
    return wrap_angle(config.net_yaw_rad + offset)


def base_placement(p_world_hit: np.ndarray, psi_des_rad: float, config: PlannerConfig) -> tuple[np.ndarray, float]:
    """(p_world_base_des (3,) with z = 0, pelvis height [m]) putting the contact template on p_world_hit."""
    r_hit = np.asarray(config.r_hit_m, dtype=float)
    p_base = np.asarray(p_world_hit, dtype=float) - rot_z(psi_des_rad) @ r_hit
    wanted = float(p_world_hit[2] - r_hit[2])
    model = config.limits.executor
    if model is not None:
        # An executor that ignores the height while walking (SONIC) keeps its standing height: plan the reach with it.
        return np.array([p_base[0], p_base[1], 0.0]), model.pelvis_height(wanted, config.min_pelvis_height_m, config.nominal_pelvis_height_m)
    height = float(np.clip(wanted, config.min_pelvis_height_m, config.nominal_pelvis_height_m))
    return np.array([p_base[0], p_base[1], 0.0]), height


def provisional_pursuit(
    crossings: Sequence[CrossingLike], pose: BasePose, config: PlannerConfig, hit_height_m: float
) -> Pursuit | None:
    """Sideways base target (2,) [m] and heading [rad] for a track too uncertain to plan on, or None.

    A far ball's range (depth) is noisy but its bearing is not: the lateral position of the predicted
    contact is known long before its distance and time are. The base keeps its x and takes the y that the
    post-bounce crossing nearest the hit plane z0 = hit_height_m [m] needs (the earliest of those)."""
    after = [c for c in crossings if c.after_bounce and float(c.v_world[0]) < 0.0]
    if not after:
        return None
    best = min(after, key=lambda c: (round(abs(float(c.p_world[2]) - hit_height_m), 3), float(c.t_s)))
    p_hit, v_hit = np.asarray(best.p_world, dtype=float), np.asarray(best.v_world, dtype=float)
    psi = desired_yaw(p_hit, v_hit, config)
    p_base, _ = base_placement(p_hit, psi, config)
    return Pursuit(np.array([pose.x_m, float(p_base[1])]), psi)


class _Candidate(NamedTuple):
    """A crossing judged by InterceptPlanner._evaluate: the plan (None when infeasible), the reasons against
    it, and, when only the arm's reach failed, the base target to pursue meanwhile."""

    plan: InterceptPlan | None
    reasons: tuple[str, ...]
    pursuit: tuple[bool, float, Pursuit] | None = None  # (after bounce, distance outside the reach [m], target)


class InterceptPlanner:
    """Stateful planner: holds the current valid plan and the most recent valid fallback."""

    def __init__(self, reach: ReachRegion, config: PlannerConfig = PlannerConfig()) -> None:
        self.reach = reach
        self.config = config
        self.current: InterceptPlan | None = None
        self.fallback: InterceptPlan | None = None
        self._t_last_valid = -math.inf

    def reset(self) -> None:
        """Forget the current and fallback plans."""
        self.current = None
        self.fallback = None
        self._t_last_valid = -math.inf

    def update(
        self,
        t_s: float,
        crossings: Sequence[CrossingLike],
        base_pose: BasePose,
        phase: SwingPhase = SwingPhase.READY,
        *,
        hit_height_m: float,
        v_world_base_xy: np.ndarray | None = None,
    ) -> Plan:
        """Plan for this cycle at time t_s [s] from the rollout's crossings and the current base pose.

        hit_height_m: the hit plane z0 [m], the preferred contact height when several crossings fit;
        v_world_base_xy: the base's measured planar velocity (2,) [m/s] (None: unknown, judged from rest)."""
        v = None if v_world_base_xy is None else np.asarray(v_world_base_xy, dtype=float)[:2]
        reasons: list[str] = []
        pursuits: list[tuple[bool, float, Pursuit]] = []
        cur = self.current
        if cur is not None:
            match = self._match(cur, crossings)
            if match is not None:
                cand = self._evaluate(t_s, match, crossings[match], base_pose, phase, v, keep=True)
                plan = cand.plan
                if plan is not None:
                    moved = float(np.linalg.norm(plan.p_world_hit - cur.p_world_hit))
                    if moved > self.config.replan_position_m or abs(plan.t_hit_s - cur.t_hit_s) > self.config.replan_time_s:
                        cur = self._accept(t_s, self._finish(plan), replaced=False)
                    else:
                        cur = self._accept(t_s, dataclasses.replace(cur, mode=phase, crossing_index=match), replaced=False)
                    return cur
                reasons.extend(cand.reasons)
                if cand.pursuit is not None:
                    pursuits.append(cand.pursuit)
            else:
                reasons.append("crossing of the current plan no longer predicted")
        best, best_key = None, None
        for index in self._order(crossings):
            cand = self._evaluate(t_s, index, crossings[index], base_pose, phase, v, keep=False)
            if cand.plan is None:
                reasons.extend(cand.reasons)
                if cand.pursuit is not None:
                    pursuits.append(cand.pursuit)
                continue
            key = self._score(cand.plan, hit_height_m)
            if best_key is None or key > best_key:
                best, best_key = cand.plan, key
        if best is not None:
            return self._accept(t_s, self._finish(best), replaced=cur is not None)
        if not crossings:
            reasons.append("no crossing of the hit plane z0 in the horizon")
        if self.current is not None:
            self.fallback = self.current
            self.current = None
        fb = self.fallback
        if fb is not None and t_s - self._t_last_valid <= self.config.fallback_max_age_s and fb.t_hit_s > t_s:
            return dataclasses.replace(fb, mode=phase, is_fallback=True, reasons=tuple(reasons))
        pursuit = None
        if pursuits:
            # Post-bounce candidates first, then the one whose contact lies nearest the reach region.
            _, _, target = min(pursuits, key=lambda c: (not c[0], c[1]))
            pursuit = Pursuit(target.p_world_base_xy[:2].copy(), target.yaw_rad)
        return NoPlan.because(t_s, reasons, phase, pursuit)

    # --- internals -----------------------------------------------------------------------------------
    def _accept(self, t_s: float, plan: InterceptPlan, replaced: bool) -> InterceptPlan:
        if replaced and self.current is not None:
            log.debug("plan replaced: t_hit %.3f -> %.3f", self.current.t_hit_s, plan.t_hit_s)
            self.fallback = self.current
        self.current = plan
        self._t_last_valid = t_s
        return plan

    def _score(self, plan: InterceptPlan, hit_height_m: float) -> tuple[bool, float]:
        """Ranking of a feasible candidate: post-bounce first (when preferred), then the time margin the base
        move leaves (capped: beyond it more time does not matter) less a penalty away from the hit plane z0."""
        cfg = self.config
        margin = (plan.t_hit_s - plan.t_plan_s) - plan.t_base_required_s
        score = min(margin, cfg.margin_cap_s) - cfg.height_weight_s_per_m * abs(float(plan.p_world_hit[2]) - hit_height_m)
        return (plan.after_bounce if cfg.prefer_after_bounce else True, score)

    def _match(self, cur: InterceptPlan, crossings: Sequence[CrossingLike]) -> int | None:
        """The crossing that is the current plan's contact: same side of the bounce, same hitting height, nearest t."""
        best, best_dt = None, self.config.match_time_tolerance_s
        for i, c in enumerate(crossings):
            dt = abs(float(c.t_s) - cur.t_hit_s)
            same_height = abs(float(c.p_world[2]) - float(cur.p_world_hit[2])) < 1e-6
            if bool(c.after_bounce) == cur.after_bounce and same_height and dt <= best_dt:
                best, best_dt = i, dt
        return best

    def _order(self, crossings: Sequence[CrossingLike]) -> list[int]:
        idx = [i for i, c in enumerate(crossings) if self.config.allow_pre_bounce or c.after_bounce]
        if self.config.prefer_after_bounce:
            idx.sort(key=lambda i: (not crossings[i].after_bounce, float(crossings[i].t_s)))
        else:
            idx.sort(key=lambda i: float(crossings[i].t_s))
        return idx

    def _evaluate(
        self, t_s: float, index: int, c: CrossingLike, pose: BasePose, phase: SwingPhase, v: np.ndarray | None,
        keep: bool,
    ) -> _Candidate:  # fmt: skip
        cfg = self.config
        tag = f"crossing {index} ({'after' if c.after_bounce else 'before'} bounce)"
        lead = float(c.t_s) - t_s
        t_min = cfg.keep_min_lead_s if keep else cfg.reaction_window_s[0]
        t_max = cfg.reaction_window_s[1]
        if not t_min <= lead <= t_max:
            return _Candidate(None, (f"{tag}: t_hit - now = {lead:.3f} s outside the reaction window [{t_min:.2f}, {t_max:.2f}] s",))
        p_hit = np.asarray(c.p_world, dtype=float)
        v_hit = np.asarray(c.v_world, dtype=float)
        if v_hit[0] >= 0.0:
            return _Candidate(None, (f"{tag}: ball moving away from the robot (v_x = {v_hit[0]:.2f} m/s)",))
        psi = desired_yaw(p_hit, v_hit, cfg)
        p_base, height = base_placement(p_hit, psi, cfg)
        model = cfg.limits.executor
        if model is not None and not model.pelvis_height_commandable:
            drop = height + float(cfg.r_hit_m[2]) - float(p_hit[2])
            if drop > cfg.max_contact_drop_m:
                return _Candidate(None, (f"{tag}: contact {drop:.2f} m below the contact template at the standing pelvis "
                                         f"height (the arm holds its stroke posture down to {cfg.max_contact_drop_m:.2f} m)",))
        if not cfg.court.in_robot_half(float(p_base[0]), float(p_base[1]), margin_m=cfg.base_court_margin_m):
            return _Candidate(None, (f"{tag}: base target ({p_base[0]:.2f}, {p_base[1]:.2f}) m outside the robot's half + margin",))
        motion = check_base_motion(pose, p_base[:2], psi, lead, cfg.limits, v)
        at = BasePose(float(p_base[0]), float(p_base[1]), psi)
        if cfg.limits.executor is not None:
            # The executor model's base lags, brakes on its weakest axis and may overshoot: judge the reach from
            # where that model puts the base at contact (navigation's law pursuing p_base), not from a trapezoid.
            yaw_at = reachable_pose(pose, p_base[:2], psi, lead, cfg.limits, v).yaw_rad
            p_at, _ = predict_pursuit(pose.p_world_xy, v, p_base[:2], lead, cfg.limits, yaw_rad=psi)
            at = BasePose(float(p_at[0]), float(p_at[1]), yaw_at)
            arrived = float(np.hypot(*(p_at - p_base[:2]))) <= cfg.arrive_tolerance_m
            motion = motion._replace(feasible=motion.feasible and arrived)
        elif not motion.feasible:
            at = reachable_pose(pose, p_base[:2], psi, lead, cfg.limits, v)
        p_pelvis_hit = rot_z(at.yaw_rad).T @ (p_hit - np.array([at.x_m, at.y_m, height]))
        if not self.reach.contains(p_pelvis_hit):
            outside = float(self.reach.distance_outside(p_pelvis_hit))
            why = f"{tag}: contact {outside:.2f} m outside the arm's reach from the pelvis pose reachable in time"
            if not motion.feasible:
                why += f" (base needs {motion.t_required_s:.2f} s for {motion.distance_m:.2f} m, {lead:.2f} s left)"
            return _Candidate(None, (why,), (bool(c.after_bounce), outside, Pursuit(p_base, psi)))
        plan = InterceptPlan(
            t_plan_s=t_s, t_hit_s=float(c.t_s), p_world_hit=p_hit.copy(), v_world_hit=v_hit.copy(),
            p_world_base_des=p_base, psi_des_rad=psi, base_height_m=height, d_swing_world=_NAN3,
            n_world_racket=_NAN3, R_world_racket=np.full((3, 3), np.nan), racket_speed_mps=math.nan,
            v_world_out=_NAN3, mode=phase, crossing_index=index, after_bounce=bool(c.after_bounce),
            required_base_speed_mps=motion.required_peak_speed_mps, t_base_required_s=motion.t_required_s,
        )  # fmt: skip
        return _Candidate(plan, ())

    def swing_direction(self, psi_rad: float) -> np.ndarray:
        """World direction (3,) of the racket at contact for a base heading: the stroke turns the template's
        contact point about the vertical axis, so it moves horizontally along z x (r_hit - axis)."""
        r = np.asarray(self.config.r_hit_m, dtype=float) - np.asarray(self.config.swing_axis_m, dtype=float)
        t = np.array([-r[1], r[0], 0.0])
        return rot_z(psi_rad) @ (t / np.linalg.norm(t))

    def _finish(self, plan: InterceptPlan) -> InterceptPlan:
        """Add the racket geometry (impact model) to an accepted candidate."""
        d_swing = self.swing_direction(plan.psi_des_rad)
        try:
            sol = plan_return_slowest(plan.p_world_hit, plan.v_world_hit, self.config.impact, self.config.court, d_swing)
        except ImpactModelError as exc:
            log.warning("return aiming failed (%s); swinging along the heading instead", exc)
            n = rot_z(plan.psi_des_rad) @ np.array([1.0, 0.0, 0.0])
            return dataclasses.replace(
                plan, d_swing_world=n, n_world_racket=n, R_world_racket=racket_orientation(n), racket_speed_mps=0.0,
                v_world_out=np.full(3, np.nan), reasons=(f"return aiming failed: {exc}",),
            )  # fmt: skip
        reasons = () if sol.feasible else (f"return not achievable: {sol.reason}",)
        return dataclasses.replace(
            plan, d_swing_world=d_swing, n_world_racket=sol.n_world.copy(),
            R_world_racket=racket_orientation(sol.n_world), racket_speed_mps=sol.racket_speed_mps,
            v_world_out=sol.v_world_out, reasons=reasons,
        )  # fmt: skip
