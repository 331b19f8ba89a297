"""Immutable snapshots of the runtime's state, handed to the console, the API and the recorder.

The loop thread builds a new Snapshot after each cycle and swaps a reference; readers never
see a half-written state and never hold a lock while they draw. Arrays inside are copies that
the runtime does not touch again (treat them as read-only).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np


class SessionState(str, Enum):
    IDLE = "idle"
    RUNNING = "running"
    PAUSED = "paused"
    STOPPED = "stopped"
    ESTOPPED = "estopped"
    FAULT = "fault"


@dataclass(frozen=True)
class RobotView:
    """Robot state for display. q_joints (29,) MuJoCo order [rad]; poses (4, 4) world frame.

    feet_planted: the stance feet of a simulated stepping gait, ((side, (x, y, z) [m], yaw [rad]), ...) of
    the ankle-roll links, world frame; feet_planned: its next footholds ((side, (x, y, z) [m]), ...); both
    empty where the backend does not know them (a real G1: SONIC does not publish its footsteps)."""

    q_joints: np.ndarray
    T_world_pelvis: np.ndarray
    T_world_camera: np.ndarray
    T_world_racket: np.ndarray | None = None
    feet_planted: tuple = ()
    feet_planned: tuple = ()


@dataclass(frozen=True)
class BallView:
    """What the pipeline believes about the ball (and, in simulation, the truth for display).

    measured_world: recent accepted measurements (N, 3) [m]; rejected_world: gated ones (M, 3);
    p_world, v_world (3,), P_pos (3, 3) of the EKF estimate, or None without a track;
    mahalanobis_sq: recent d^2 values (K,) of the measurements the filter gated, accepted or not;
    mahalanobis_t_s: their measurement times (K,) [s] (empty where unknown); mahalanobis_accepted (K,) bool:
    whether each passed the gate; truth_world (3,) only in simulation.
    """

    measured_world: np.ndarray
    rejected_world: np.ndarray
    p_world: np.ndarray | None
    v_world: np.ndarray | None
    P_pos: np.ndarray | None
    confidence: float
    mahalanobis_sq: np.ndarray
    truth_world: np.ndarray | None = None
    mahalanobis_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    mahalanobis_accepted: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))


@dataclass(frozen=True)
class PredictionView:
    """Predicted trajectory (N, 3) [m] with the bounce, landing point/time, hit-plane crossings."""

    trajectory_world: np.ndarray
    landing_world: np.ndarray | None
    landing_t_s: float | None
    crossings_world: np.ndarray  # (K, 3)
    hit_height_m: float
    export_ok: bool
    export_reasons: tuple[str, ...]


@dataclass(frozen=True)
class PlanView:
    """The active plan and the fallback (pipeline.planning.intercept.InterceptPlan or None)."""

    current: Any | None
    fallback: Any | None


@dataclass(frozen=True)
class SwingView:
    """Swing phase name (APPROACH/COCK/...), progress in [0, 1] and recent transition events."""

    phase: str
    progress: float
    events: tuple[Any, ...]


@dataclass(frozen=True)
class TargetsView:
    """Task-space targets in the world frame (4, 4): head, left and right wrist; nav command."""

    T_world_head: np.ndarray | None
    T_world_left_wrist: np.ndarray | None
    T_world_right_wrist: np.ndarray | None
    base_height_m: float | None
    nav_speed_mps: float | None
    nav_mode: str | None


@dataclass(frozen=True)
class CameraView:
    """Latest head-camera image for display (downscaled RGB uint8) with detection and track."""

    t_s: float
    rgb: np.ndarray | None
    box: tuple[float, float, float, float] | None  # x1, y1, x2, y2 in `rgb` pixels
    track_centre: tuple[float, float] | None
    confidence: float | None
    scale: float  # rgb pixels per original-image pixel


@dataclass(frozen=True)
class SessionStats:
    """Outcomes of this session: trials, hits, returns, misses by reason, last outcome."""

    trials: int = 0
    hits: int = 0
    returns: int = 0
    misses: dict[str, int] = field(default_factory=dict)
    last_outcome: dict[str, Any] | None = None


@dataclass(frozen=True)
class LoopMetrics:
    """Measured loop rates [Hz], jitter [ms], frame-to-command latency [ms] and counters.

    rates_hz: runs per second of the runtime clock (simulated time in simulation: in lockstep it
    equals the target by construction); wall_rates_hz: runs per second of the wall clock, what the
    machine achieved; compute_ms_median / compute_ms_p99: compute per run of each loop [ms];
    missed_period: a loop paced to the wall clock (real time) runs more than 10 % below its target
    on the wall clock; paced: the loops were paced to the wall clock (real time).
    latency_ms_*: frame arrival to the SONIC message that used it [ms], on the wall clock when paced
    (the wait for the command tick, its lateness and the compute), on the runtime clock in lockstep;
    compute_latency_ms_*: wall time from polling the frame to publishing: the compute, plus the wait
    for the command tick when the frame was polled at a tick without one.
    real_time_factor: runtime seconds per wall second.
    """

    rates_hz: dict[str, float] = field(default_factory=dict)
    targets_hz: dict[str, float] = field(default_factory=dict)
    jitter_ms: dict[str, float] = field(default_factory=dict)
    latency_ms_median: float | None = None
    latency_ms_p99: float | None = None
    counters: dict[str, int] = field(default_factory=dict)
    real_time_factor: float | None = None
    wall_rates_hz: dict[str, float] = field(default_factory=dict)
    compute_ms_median: dict[str, float | None] = field(default_factory=dict)
    compute_ms_p99: dict[str, float | None] = field(default_factory=dict)
    missed_period: dict[str, bool] = field(default_factory=dict)
    paced: bool = False
    compute_latency_ms_median: float | None = None
    compute_latency_ms_p99: float | None = None


@dataclass(frozen=True)
class Snapshot:
    """Everything a reader may show, at one instant of the runtime."""

    seq: int
    t_s: float
    wall_time_s: float
    state: SessionState
    backend: str
    realtime: bool
    robot: RobotView | None
    ball: BallView | None
    prediction: PredictionView | None
    plans: PlanView
    swing: SwingView
    targets: TargetsView | None
    camera: CameraView | None
    stats: SessionStats
    metrics: LoopMetrics
    params: dict[str, Any]
    errors: tuple[str, ...]
    recording_path: str | None
