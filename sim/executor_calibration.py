"""Fit the sonic executor's base response and measure the arm's tracking lag from a recording of commands and g1_debug.

Input (pure numpy; the MCAP reading lives in cyboracket_console.commands.calibrate_executor):
- the planner messages with their receipt times,
- the g1_debug samples: time, ``base_trans_target`` (SONIC's planner reference: on a real G1 the only base
  trajectory g1_debug carries; ``base_trans_measured`` is a placeholder), ``base_quat_target``, ``body_q``
  and ``body_q_target``.

Base fit (planner): the recorded command stream is replayed through sim.sonic_base.SonicBase with candidate
parameters and the reference root path is compared with ``base_trans_target`` (least squares on the
velocity, which does not accumulate an offset). The lag (pick-up delay + look-ahead, as one
``pickup`` delay with the planner phase), the root spring's halflife and the speed band tops are
fitted by Nelder-Mead, the planner phase by a grid. Bands the recording never commands beyond cannot
be identified; they keep their prior values and are reported as such.

Envelope (G1): where the recording also has a measured base path (the pipeline's pose estimate, leg odometry
over g1_debug, which the runtime records as ``/robot/state``; g1_debug itself has no position), the
accelerations and speed it held at a plateau are the envelope's limits.

Arm lag: the delay that best aligns ``body_q`` with ``body_q_target`` (cross-correlation of the joint
velocities, upper-body joints that moved, sub-sample by parabolic interpolation).
"""
from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass

import numpy as np

from pipeline.sonic.protocol import PlannerMessage
from sim.sonic_base import MOVING_MODES, SonicBase, SonicBaseConfig

log = logging.getLogger(__name__)

UPPER_BODY_SLICE = slice(12, 29)  # waist (3) + arms (14) in the G1's MuJoCo joint order


class CalibrationError(ValueError):
    """A recording that cannot be fitted (too short, no motion, missing fields)."""


@dataclass(frozen=True, kw_only=True)
class BaseSamples:
    """g1_debug's base reference: t_s (n,) [s], p_xy (n, 2) [m] of ``base_trans_target``."""

    t_s: np.ndarray
    p_xy: np.ndarray


@dataclass(frozen=True, kw_only=True)
class CalibrationResult:
    """The fitted base config, the residual RMS of the reference velocity [m/s], which fields the data
    identified, and the arm tracking lag [s] (None without arm motion)."""

    base: SonicBaseConfig
    velocity_rms_mps: float
    identified: tuple[str, ...]
    arm_tracking_lag_s: float | None


def replay_reference(config: SonicBaseConfig, messages: list[tuple[float, PlannerMessage]], t_s: np.ndarray,
                     dt_s: float = 0.005) -> np.ndarray:  # fmt: skip
    """The planner reference p_xy (n, 2) [m] at times t_s of a SonicBase fed the timed messages."""
    base = SonicBase(config)
    t0 = float(min(t_s[0], messages[0][0] if messages else t_s[0]))
    base.reset(t_s=t0)
    out = np.zeros((len(t_s), 2))
    k_msg, k_out, t = 0, 0, t0
    t_end = float(t_s[-1])
    while k_out < len(t_s):
        while k_msg < len(messages) and messages[k_msg][0] <= t + 1e-12:
            base.receive(messages[k_msg][1], messages[k_msg][0])
            k_msg += 1
        while k_out < len(t_s) and t_s[k_out] <= t + 1e-12:
            out[k_out] = base.p_ref_xy
            k_out += 1
        if t > t_end + dt_s:
            break
        base.step(t, dt_s)
        t += dt_s
    out[k_out:] = base.p_ref_xy
    return out


def _velocity(t_s: np.ndarray, p_xy: np.ndarray) -> np.ndarray:
    return np.gradient(p_xy, t_s, axis=0)


_BAND_FIELD = {1: "slow_walk_band_mps", 2: "walk_band_mps", 3: "run_band_mps"}


def _commanded_speeds(messages: list[tuple[float, PlannerMessage]]) -> dict[int, float]:
    """Highest positive commanded speed [m/s] per moving mode that the recording used."""
    top: dict[int, float] = {}
    for _, msg in messages:
        if msg.mode in MOVING_MODES and msg.speed > 0 and np.linalg.norm(msg.movement[:2]) > 1e-5:
            top[msg.mode] = max(top.get(msg.mode, 0.0), float(msg.speed))
    return top


def fit_base(messages: list[tuple[float, PlannerMessage]], samples: BaseSamples,
             prior: SonicBaseConfig | None = None, max_iterations: int = 300) -> tuple[SonicBaseConfig, float, tuple[str, ...]]:  # fmt: skip
    """Fit the base response of SonicBase to a recorded planner reference; returns (config, velocity RMS, identified).

    The recorded reference is the planner's (g1_debug's ``base_trans_target``), so the G1 envelope (acceleration,
    speed cap) does not act on it; the fit identifies the planner's part: its lag, its spring and its bands. The
    pick-up jitter is fitted as a fixed delay d at a fitted planner phase and written back as SONIC's uniform
    pick-up jitter of that mean (``pickup_jitter_s`` = 2 d).
    """
    from scipy.optimize import minimize

    prior = prior or SonicBaseConfig()
    if len(samples.t_s) < 20 or not messages:
        raise CalibrationError("the recording needs at least 20 g1_debug samples and one planner message")
    v_rec = _velocity(samples.t_s, samples.p_xy)
    if float(np.abs(v_rec).max()) < 0.1:
        raise CalibrationError("the base reference never moved faster than 0.1 m/s: nothing to fit")
    commanded = _commanded_speeds(messages)
    band_modes = sorted(commanded)

    def config_of(x: np.ndarray, phase: float) -> SonicBaseConfig:
        halflife, delay = float(np.exp(x[0])), float(max(x[1], 0.0))
        bands = {}
        for i, m in enumerate(band_modes):
            lo, _ = prior.band(m)
            bands[_BAND_FIELD[m]] = (lo, max(float(x[2 + i]), lo))
        # The replay is deterministic: a fixed pick-up delay at a fixed planner phase.
        return dataclasses.replace(prior, position_halflife_s=halflife, pickup_jitter_s=0.0, pickup_delay_s=delay,
                                   planner_phase_s=float(phase), **bands)  # fmt: skip

    def cost(x: np.ndarray, phase: float) -> float:
        try:
            cfg = config_of(x, phase)
        except ValueError:
            return 1e6
        p = replay_reference(cfg, messages, samples.t_s, dt_s=0.01)
        return float(np.mean(np.sum((_velocity(samples.t_s, p) - v_rec) ** 2, axis=1)))

    x0 = np.array([math.log(prior.position_halflife_s), 0.5 * prior.pickup_jitter_s,
                   *[min(prior.band(m)[1], commanded[m]) for m in band_modes]])  # fmt: skip
    phases = np.linspace(0.0, prior.planner_period_s, 10, endpoint=False)
    best_phase = min(phases, key=lambda ph: cost(x0, ph))
    res = minimize(cost, x0, args=(best_phase,), method="Nelder-Mead",
                   options={"maxiter": max_iterations, "xatol": 1e-3, "fatol": 1e-7})  # fmt: skip
    fine = [ph % prior.planner_period_s for ph in best_phase + np.linspace(-0.008, 0.008, 5)]
    best_phase = min(fine, key=lambda ph: cost(res.x, ph))
    cfg = config_of(res.x, best_phase)
    delay = float(max(res.x[1], 0.0))
    # Report the delay as SONIC's parameters carry it: a uniform pick-up jitter with that mean, seeded phase.
    fitted = dataclasses.replace(cfg, pickup_jitter_s=2.0 * delay, pickup_delay_s=0.0, planner_phase_s=None)
    identified = ["position_halflife_s", "pickup_jitter_s"]
    for m in band_modes:
        field_name = _BAND_FIELD[m]
        # A band whose top lies above every commanded speed (or above the cap, which clamps the command too) never
        # clamped anything: the data cannot tell where its top is.
        if getattr(fitted, field_name)[1] >= min(commanded[m], prior.max_speed_mps) - 0.02:
            fitted = dataclasses.replace(fitted, **{field_name: prior.band(m)})
        else:
            identified.append(field_name)
    identified = tuple(identified)
    return fitted, math.sqrt(float(res.fun)), identified


def _plateau(values: np.ndarray, min_fraction: float = 0.02, tolerance: float = 0.04) -> float | None:
    """The level of a saturation plateau at the top of values (>= min_fraction of the samples within tolerance of
    the 99.8th percentile), or None when the top is a peak, not a plateau (the limit was not reached)."""
    if values.size < 50:
        return None
    top = float(np.percentile(values, 99.8))
    if top <= 0:
        return None
    near = values[np.abs(values - top) <= tolerance * top]
    return float(np.median(near)) if near.size >= min_fraction * values.size else None


def fit_envelope(t_s: np.ndarray, p_xy_measured: np.ndarray, yaw_rad: np.ndarray) -> dict[str, float]:
    """The G1 envelope a measured base path (the simulator's pelvis, or odometry) saturated: forward / backward /
    sideways acceleration [m/s^2] and speed [m/s]; a limit the path never held is left out."""
    v = _velocity(t_s, p_xy_measured)
    a = _velocity(t_s, v)
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    a_fwd, a_lat = c * a[:, 0] + s * a[:, 1], -s * a[:, 0] + c * a[:, 1]
    found = {"max_accel_forward_mps2": _plateau(a_fwd), "max_accel_backward_mps2": _plateau(-a_fwd),
             "max_accel_lateral_mps2": _plateau(np.abs(a_lat)), "max_speed_mps": _plateau(np.linalg.norm(v, axis=1))}  # fmt: skip
    return {k: v for k, v in found.items() if v is not None}


def tracking_lag_s(t_s: np.ndarray, q_target: np.ndarray, q: np.ndarray, max_lag_s: float = 0.3,
                   min_motion_rad: float = 0.05) -> float | None:  # fmt: skip
    """Delay [s] that best aligns q (n, k) with q_target (n, k), in [-max_lag_s, max_lag_s] (negative: q leads, as
    when the servo reference extrapolates the 50 Hz targets): cross-correlation of the joint velocities, summed over
    the joints whose target moved more than min_motion_rad; None when none did. Uniform sampling is assumed."""
    t_s = np.asarray(t_s, float)
    dt = float(np.median(np.diff(t_s)))
    q_target, q = np.atleast_2d(np.asarray(q_target, float).T).T, np.atleast_2d(np.asarray(q, float).T).T
    moved = np.ptp(q_target, axis=0) > min_motion_rad
    if not np.any(moved) or len(t_s) < 10:
        return None
    dr = np.diff(q_target[:, moved], axis=0)
    dq = np.diff(q[:, moved], axis=0)
    dr -= dr.mean(axis=0)
    dq -= dq.mean(axis=0)
    n_lag = max(1, int(round(max_lag_s / dt)))
    lags = np.arange(-n_lag, n_lag + 1)
    n = len(dr)
    score = np.array([np.sum(dr[: n - k] * dq[k:]) / (n - k) if k >= 0 else np.sum(dr[-k:] * dq[: n + k]) / (n + k)
                      for k in lags])  # fmt: skip
    i = int(np.argmax(score))
    frac = 0.0
    if 0 < i < len(lags) - 1:  # parabolic peak
        y0, y1, y2 = score[i - 1], score[i], score[i + 1]
        denom = y0 - 2 * y1 + y2
        frac = 0.5 * (y0 - y2) / denom if denom != 0 else 0.0
    return float((lags[i] + frac) * dt)


def calibrate(messages: list[tuple[float, PlannerMessage]], debug: list[dict], prior: SonicBaseConfig | None = None,
              max_iterations: int = 300, measured_path: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> CalibrationResult:  # fmt: skip
    """Fit a recording: ``debug`` holds g1_debug dicts with ``t_s`` (or ``sim_time_s``) and the fields above;
    ``measured_path``: (t_s (n,) [s], p_xy (n, 2) [m], yaw (n,) [rad]) of the estimated pelvis, for the envelope."""
    prior = prior or SonicBaseConfig()
    rows = [d for d in debug if d.get("base_trans_target")]
    if len(rows) < 20:
        raise CalibrationError(f"need at least 20 g1_debug samples with base_trans_target, got {len(rows)}")
    t = np.array([float(d.get("t_s", d.get("sim_time_s"))) for d in rows])
    p = np.array([d["base_trans_target"][:2] for d in rows], dtype=float)
    # The envelope first: its speed cap also clamps the planner's command.
    envelope: dict[str, float] = {}
    if measured_path is not None and len(measured_path[0]) >= 50:
        tm, pm, yaw = (np.asarray(a, dtype=float) for a in measured_path)
        envelope = fit_envelope(tm, pm[:, :2], yaw)
    prior = dataclasses.replace(prior, **envelope)
    base, rms, identified = fit_base(sorted(messages, key=lambda m: m[0]), BaseSamples(t_s=t, p_xy=p), prior, max_iterations)
    identified = (*identified, *envelope)
    lag = None
    arm = [d for d in rows if d.get("body_q") and d.get("body_q_target")]
    if len(arm) >= 10:
        ta = np.array([float(d.get("t_s", d.get("sim_time_s"))) for d in arm])
        q = np.array([d["body_q"] for d in arm])[:, UPPER_BODY_SLICE]
        qt = np.array([d["body_q_target"] for d in arm])[:, UPPER_BODY_SLICE]
        lag = tracking_lag_s(ta, qt, q)
    return CalibrationResult(base=base, velocity_rms_mps=rms, identified=identified, arm_tracking_lag_s=lag)
