"""The plan types shared by the planner, the swing machine and the target generator (no logic, no cycle).

A planning cycle yields either an ``InterceptPlan`` (a feasible contact: Pi_t of paper V-A) or a
``NoPlan`` (the reasons there is none, and where the base should head meanwhile). Consumers test
``plan.valid`` (True on InterceptPlan, False on NoPlan) or ``isinstance``. The swing phase and the
reach region protocol live here too, so that intercept.py, swing.py and the targets import this
module instead of each other.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import ClassVar, NamedTuple, Protocol, Union

import numpy as np


class SwingPhase(IntEnum):
    """Execution phase; COCK, CONTACT and FOLLOW_THROUGH are the sub-phases of the paper's SWING mode."""

    READY = 0
    APPROACH = 1
    COCK = 2
    CONTACT = 3
    FOLLOW_THROUGH = 4
    RECOVER = 5
    STOPPED = 6

    @property
    def is_swinging(self) -> bool:
        """True in COCK, CONTACT and FOLLOW_THROUGH."""
        return self in (SwingPhase.COCK, SwingPhase.CONTACT, SwingPhase.FOLLOW_THROUGH)

    @property
    def paper_mode(self) -> str:
        """The paper's m_t: APPROACH, SWING or RECOVER (READY and STOPPED map to themselves)."""
        return "SWING" if self.is_swinging else self.name


class ReachRegion(Protocol):
    """Reachable region of the racket contact point, points given in the pelvis frame [m]."""

    def contains(self, p_pelvis: np.ndarray) -> bool: ...

    def distance_outside(self, p_pelvis: np.ndarray) -> float: ...


class CrossingLike(Protocol):
    """A hit-plane crossing from the rollout (pipeline.estimation.prediction.Crossing)."""

    t_s: float
    p_world: np.ndarray
    v_world: np.ndarray
    after_bounce: bool


@dataclass(frozen=True, kw_only=True)
class InterceptPlan:
    """Pi_t = (t_hit, p_hit, p_base_des, psi_des, d_swing, m_t) plus what the later stages need; always feasible.

    t_plan_s: planning time [s]; t_hit_s: contact time [s]
    p_world_hit, v_world_hit: ball position and velocity at contact (3,) [m, m/s]
    p_world_base_des: base (pelvis) target on the ground, z = 0 (3,) [m]; psi_des_rad: target heading [rad]
    base_height_m: pelvis height for the contact [m]
    d_swing_world: unit racket-velocity direction at contact (3,)
    n_world_racket: unit string normal at contact (3,); R_world_racket: racket frame, x = n (3, 3)
    racket_speed_mps: racket speed at contact [m/s]; v_world_out: intended outgoing ball velocity (3,) [m/s]
    mode: swing phase the plan was made in (m_t)
    valid: always True (an infeasible cycle is a NoPlan); kept as a field so that ``plan.valid`` reads alike
    reasons: for a fallback, why the fresh candidates failed; else notes on the return (e.g. not achievable)
    crossing_index: index in the crossing list (-1 if none); after_bounce: contact after the bounce
    required_base_speed_mps: smallest peak base speed that arrives in time [m/s]
    t_base_required_s: time the base move needs, latency included [s]
    is_fallback: this is the most recent valid plan re-issued while no fresh candidate is valid
    """

    t_plan_s: float
    t_hit_s: float
    p_world_hit: np.ndarray
    v_world_hit: np.ndarray
    p_world_base_des: np.ndarray
    psi_des_rad: float
    base_height_m: float
    d_swing_world: np.ndarray
    n_world_racket: np.ndarray
    R_world_racket: np.ndarray
    racket_speed_mps: float
    v_world_out: np.ndarray
    mode: SwingPhase
    valid: bool = True
    reasons: tuple[str, ...] = ()
    crossing_index: int = -1
    after_bounce: bool = False
    required_base_speed_mps: float = math.nan
    t_base_required_s: float = math.nan
    is_fallback: bool = False

    def __post_init__(self) -> None:
        if self.valid is not True:
            raise ValueError("an InterceptPlan is a feasible contact (valid=True); an infeasible cycle is a NoPlan")


class Pursuit(NamedTuple):
    """Where the base heads while there is no plan: planar target (2,) [m] and heading [rad]."""

    p_world_base_xy: np.ndarray
    yaw_rad: float


@dataclass(frozen=True, kw_only=True)
class NoPlan:
    """A planning cycle without a feasible contact.

    t_plan_s: planning time [s]; mode: swing phase at that time
    reasons: why no candidate was feasible (one line per rejected crossing, or a global reason)
    pursuit: the base target of the candidate whose contact came nearest the arm's reach, or of the
        provisional (not yet exported) track: the base heads there so that a ball out of reach now comes
        within reach as the base closes in (None: stay)
    """

    valid: ClassVar[bool] = False
    is_fallback: ClassVar[bool] = False

    t_plan_s: float
    reasons: tuple[str, ...]
    mode: SwingPhase = SwingPhase.READY
    pursuit: Pursuit | None = None

    @classmethod
    def because(cls, t_plan_s: float, reasons: Sequence[str], mode: SwingPhase = SwingPhase.READY,
                pursuit: Pursuit | None = None) -> NoPlan:  # fmt: skip
        """A NoPlan with the reasons as a tuple."""
        return cls(t_plan_s=float(t_plan_s), reasons=tuple(reasons), mode=mode, pursuit=pursuit)


Plan = Union[InterceptPlan, NoPlan]
