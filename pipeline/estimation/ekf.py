"""Extended Kalman filter for the ball (paper IV-C): functional predict/update core and a thin filter.

State x = [p, v] (6,) in the world (odom) frame so that robot motion never looks like ball
motion; base-frame views are derived with ``BallEstimate.in_frame``. Measurement z = H x + n
with H = [I 0] and n ~ N(0, R_meas) (paper eq. ekf_measurement).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from pipeline.estimation.dynamics import (
    STATE_DIM,
    BallModel,
    ball_acceleration,
    bounce_jacobian,
    bounce_velocity,
    process_noise,
    propagate,
)

H = np.hstack([np.eye(3), np.zeros((3, 3))])  # (3, 6)
_EYE6 = np.eye(STATE_DIM)


class EstimationError(ValueError):
    """An input to the estimator is malformed (non-finite values, wrong shape, time going backwards)."""


@lru_cache(maxsize=64)
def chi2_gate_threshold(confidence: float, dof: int = 3) -> float:
    """Chi-square quantile tau for a Mahalanobis gate: d^2 < tau accepts `confidence` of true points."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"gate confidence must lie in (0, 1), got {confidence}")
    from scipy.stats import chi2

    return float(chi2.ppf(confidence, dof))


@dataclass(frozen=True, kw_only=True)
class EkfConfig:
    """Filter parameters.

    model: ball physics (k1, k2, e, z_b, radius)
    accel_psd: process-noise spectral density q [m^2/s^3] (see dynamics.process_noise); small
        because the model matches a spinless ball; raise it (~0.5) for balls hit with heavy spin
    gate_confidence: chi-square confidence of the Mahalanobis gate (3 dof) [-]
    default_meas_sigma_m: isotropic measurement sigma when a measurement has no R [m]
    init_max_gap_s: two measurements further apart than this do not initialise a track [s]
    init_vel_sigma_floor_mps: floor on the initial velocity sigma [m/s]
    reset_gap_s: a track with no accepted update for this long is dropped [s]
    max_consecutive_rejections: this many gated-out measurements in a row drop the track [-]
    bounce_pos_inflation_m: position sigma added at a bounce [m]
    bounce_vel_inflation_mps: velocity sigma added at a bounce [m/s]
    confidence_updates: accepted updates for full confidence [-]
    confidence_timescale_s: confidence decays as exp(-staleness / this) [s]
    """

    model: BallModel = field(default_factory=BallModel)
    accel_psd: float = 0.01
    gate_confidence: float = 0.997
    default_meas_sigma_m: float = 0.03
    init_max_gap_s: float = 0.1
    init_vel_sigma_floor_mps: float = 0.5
    reset_gap_s: float = 0.5
    max_consecutive_rejections: int = 8
    bounce_pos_inflation_m: float = 0.01
    bounce_vel_inflation_mps: float = 0.3
    confidence_updates: int = 10
    confidence_timescale_s: float = 0.25

    @property
    def gate_threshold(self) -> float:
        return chi2_gate_threshold(self.gate_confidence, 3)


class PredictResult(NamedTuple):
    x: np.ndarray  # (6,) prior mean
    P: np.ndarray  # (6, 6) prior covariance
    bounced: bool


class UpdateResult(NamedTuple):
    x: np.ndarray  # (6,) posterior mean
    P: np.ndarray  # (6, 6) posterior covariance
    innovation: np.ndarray  # (3,) r = z - H x_prior
    S: np.ndarray  # (3, 3) innovation covariance
    mahalanobis_sq: float  # d^2 = r^T S^-1 r


def predict(x: np.ndarray, P: np.ndarray, dt_s: float, config: EkfConfig) -> PredictResult:
    """EKF prediction over dt with the gravity-drag model, bounce included, P+ = F P F^T + Q."""
    if dt_s < 0:
        raise EstimationError(f"cannot predict backwards in time (dt = {dt_s} s)")
    if dt_s == 0:
        return PredictResult(x.copy(), P.copy(), False)
    x_next, F, bounced = propagate(x, dt_s, config.model)
    P_next = F @ P @ F.T + process_noise(dt_s, config.accel_psd)
    if bounced:
        P_next = _inflate_for_bounce(P_next, config)
    return PredictResult(x_next, 0.5 * (P_next + P_next.T), bounced)


def update(x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray) -> UpdateResult:
    """Kalman update with a position measurement, Joseph-form covariance; no gating here."""
    r = z - x[:3]
    S = P[:3, :3] + R
    PHt = P[:, :3]  # P H^T (6, 3)
    # One solve gives both the gain K = P H^T S^-1 (S symmetric) and S^-1 r for d^2.
    sol = np.linalg.solve(S, np.column_stack([PHt.T, r]))  # (3, 7)
    K = sol[:, :6].T
    d2 = float(r @ sol[:, 6])
    x_post = x + K @ r
    IKH = _EYE6 - K @ H
    P_post = IKH @ P @ IKH.T + K @ R @ K.T
    return UpdateResult(x_post, 0.5 * (P_post + P_post.T), r, S, d2)


def apply_bounce_if_below(x: np.ndarray, P: np.ndarray, config: EkfConfig) -> tuple[np.ndarray, np.ndarray, bool]:
    """Paper's bounce update: if p_z < z_b and v_z < 0, reflect v_z (and apply friction), inflate P."""
    model = config.model
    if not (x[2] < model.bounce_height_m and x[5] < 0.0):
        return x, P, False
    J = bounce_jacobian(x[3:], model)
    x_new = x.copy()
    x_new[3:] = bounce_velocity(x[3:], model)
    P_new = _inflate_for_bounce(J @ P @ J.T, config)
    return x_new, 0.5 * (P_new + P_new.T), True


def _inflate_for_bounce(P: np.ndarray, config: EkfConfig) -> np.ndarray:
    P = P.copy()
    P[:3, :3] += config.bounce_pos_inflation_m**2 * np.eye(3)
    P[3:, 3:] += config.bounce_vel_inflation_mps**2 * np.eye(3)
    return P


@dataclass(frozen=True)
class BallEstimate:
    """B_t = (p, v, c): the filtered ball state handed to prediction and planning.

    t_s: time of the state [s]; x: [p, v] (6,) world frame [m, m/s]; P: covariance (6, 6);
    confidence: c in [0, 1]; n_updates: accepted measurements in this track;
    last_update_s: time of the last accepted measurement [s]; track_id: increments at each reset;
    bounces: ground contacts of this track up to t_s [-].
    """

    t_s: float
    x: np.ndarray
    P: np.ndarray
    confidence: float
    n_updates: int
    last_update_s: float
    track_id: int
    bounces: int = 0

    @property
    def p_world(self) -> np.ndarray:
        return self.x[:3]

    @property
    def v_world(self) -> np.ndarray:
        return self.x[3:]

    @property
    def P_pos(self) -> np.ndarray:
        return self.P[:3, :3]

    def in_frame(self, T_frame_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (3,), velocity (3,) and position covariance (3, 3) in another frame F."""
        R, t = T_frame_world[:3, :3], T_frame_world[:3, 3]
        return R @ self.p_world + t, R @ self.v_world, R @ self.P_pos @ R.T


class FilterStep(NamedTuple):
    """What one measurement did to the filter."""

    accepted: bool
    reason: str  # "updated", "initialised", "pending_init", "gated", "reset", "invalid"
    mahalanobis_sq: float | None
    estimate: BallEstimate | None


class BallFilter:
    """Stateful wrapper: track initialisation, gating, reset after a gap or repeated rejections.

    Not thread-safe: one owner (the perception loop) calls it; others read BallEstimate copies.
    """

    def __init__(self, config: EkfConfig | None = None) -> None:
        self.config = config or EkfConfig()
        self._x: np.ndarray | None = None
        self._P: np.ndarray | None = None
        self._t: float | None = None
        self._last_update_t: float | None = None
        self._n_updates = 0
        self._rejections = 0
        self._track_bounces = 0
        self._track_id = 0
        self._pending: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.counters = {"updates": 0, "gated": 0, "resets": 0, "invalid": 0, "bounces": 0}

    @property
    def initialised(self) -> bool:
        return self._x is not None

    def reset(self) -> None:
        """Drop the track; the next measurements start a new one."""
        if self._x is not None:
            self.counters["resets"] += 1
        self._x = self._P = self._t = self._last_update_t = None
        self._n_updates = 0
        self._rejections = 0
        self._track_bounces = 0
        self._pending.clear()

    def set_config(self, config: EkfConfig) -> None:
        """Apply a new config (live tuning); the track is kept."""
        self.config = config

    def step(self, t_s: float, z_world: np.ndarray, R_world: np.ndarray | None = None) -> FilterStep:
        """Process one 3D measurement taken at t_s; returns what happened and the posterior."""
        z = np.asarray(z_world, dtype=float).reshape(-1)
        R = self._measurement_cov(R_world)
        if z.shape != (3,) or not np.all(np.isfinite(z)) or R is None or not math.isfinite(t_s):
            self.counters["invalid"] += 1
            return FilterStep(False, "invalid", None, self.estimate())
        if self._t is not None and t_s < self._t:
            self.counters["invalid"] += 1
            return FilterStep(False, "invalid", None, self.estimate())
        if self._x is not None and self._last_update_t is not None and t_s - self._last_update_t > self.config.reset_gap_s:
            self.reset()
        if self._x is None:
            return self._try_initialise(t_s, z, R)
        x_prior, P_prior, bounced = predict(self._x, self._P, t_s - self._t, self.config)
        self.counters["bounces"] += int(bounced)
        self._track_bounces += int(bounced)
        self._x, self._P, self._t = x_prior, P_prior, t_s
        try:
            post = update(x_prior, P_prior, z, R)  # one solve gives the gate's d^2 and the posterior
        except np.linalg.LinAlgError:
            self.counters["invalid"] += 1
            return FilterStep(False, "invalid", None, self.estimate())
        d2 = post.mahalanobis_sq
        if d2 >= self.config.gate_threshold:
            self.counters["gated"] += 1
            self._rejections += 1
            if self._rejections >= self.config.max_consecutive_rejections:
                self.reset()
                self._pending.append((t_s, z, R))
                return FilterStep(False, "reset", d2, None)
            return FilterStep(False, "gated", d2, self.estimate())
        x_post, P_post, b = apply_bounce_if_below(post.x, post.P, self.config)
        self.counters["bounces"] += int(b)
        self._x, self._P = x_post, P_post
        self._last_update_t = t_s
        self._n_updates += 1
        self._rejections = 0
        self.counters["updates"] += 1
        return FilterStep(True, "updated", d2, self.estimate())

    def estimate(self) -> BallEstimate | None:
        """The posterior at the last processed time, or None without a track."""
        if self._x is None:
            return None
        return self._make_estimate(self._t, self._x, self._P)

    def predict_to(self, t_s: float) -> BallEstimate | None:
        """The estimate propagated (not stored) to t_s >= the filter time, for planning."""
        if self._x is None:
            return None
        if t_s <= self._t:
            return self.estimate()
        x, P, bounced = predict(self._x, self._P, t_s - self._t, self.config)
        return self._make_estimate(t_s, x, P, self._track_bounces + int(bounced))

    def _make_estimate(self, t_s: float, x: np.ndarray, P: np.ndarray, bounces: int | None = None) -> BallEstimate:
        cfg = self.config
        staleness = max(0.0, t_s - (self._last_update_t if self._last_update_t is not None else t_s))
        conf = min(1.0, self._n_updates / max(cfg.confidence_updates, 1)) * math.exp(-staleness / cfg.confidence_timescale_s)
        bounces = self._track_bounces if bounces is None else bounces
        return BallEstimate(t_s, x.copy(), P.copy(), conf, self._n_updates, self._last_update_t or t_s, self._track_id, bounces)

    def _measurement_cov(self, R_world: np.ndarray | None) -> np.ndarray | None:
        if R_world is None:
            return self.config.default_meas_sigma_m**2 * np.eye(3)
        R = np.asarray(R_world, dtype=float)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            return None
        R = 0.5 * (R + R.T)
        if np.linalg.eigvalsh(R)[0] <= 0.0:
            return None
        return R

    def _try_initialise(self, t_s: float, z: np.ndarray, R: np.ndarray) -> FilterStep:
        self._pending = [m for m in self._pending if t_s - m[0] <= self.config.init_max_gap_s and t_s > m[0]]
        if not self._pending:
            self._pending.append((t_s, z, R))
            return FilterStep(False, "pending_init", None, None)
        t0, z0, R0 = self._pending[-1]
        dt = t_s - t0
        model = self.config.model
        v = (z - z0) / dt
        # Finite difference gives the mean velocity over dt; move it to t_s with the model.
        v = v + 0.5 * ball_acceleration(v, model) * dt
        x = np.concatenate([z, v])
        P = np.zeros((STATE_DIM, STATE_DIM))
        P[:3, :3] = R
        P[:3, 3:] = P[3:, :3] = R / dt
        P[3:, 3:] = (R + R0) / (dt * dt) + self.config.init_vel_sigma_floor_mps**2 * np.eye(3)
        self._x, self._P, self._t = x, 0.5 * (P + P.T), t_s
        self._last_update_t = t_s
        self._n_updates = 2
        self._rejections = 0
        self._track_bounces = 0
        self._track_id += 1
        self._pending.clear()
        return FilterStep(True, "initialised", None, self.estimate())
