"""Snapshot -> JSON-ready dicts: the full state for GET /api/state, a compact frame for the telemetry WebSocket.

Non-finite numbers become null (JSON has no NaN); arrays become nested lists rounded to
millimetres/milliseconds where that is all a display needs, so a telemetry frame stays small.
"""
from __future__ import annotations

import dataclasses
import math
from enum import Enum
from typing import Any

import numpy as np

from cyboracket_console.api.schemas import PlanSummary
from cyboracket_console.runtime.snapshot import LoopMetrics, SessionStats, Snapshot


def to_jsonable(value: Any, digits: int = 4) -> Any:
    """Recursively convert numpy arrays, enums, dataclasses and NamedTuples into JSON types."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, Enum):
        return value.name if isinstance(value.value, int) else value.value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        return round(f, digits) if math.isfinite(f) else None
    if isinstance(value, np.ndarray):
        if value.dtype == np.uint8 and value.ndim == 3:
            return {"image_shape": list(value.shape)}  # images go through the 3D console, not JSON
        return to_jsonable(value.tolist(), digits)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_jsonable(getattr(value, f.name), digits) for f in dataclasses.fields(value)}
    if isinstance(value, tuple) and hasattr(value, "_fields"):
        return {k: to_jsonable(v, digits) for k, v in zip(value._fields, value)}
    if isinstance(value, dict):
        return {str(k): to_jsonable(v, digits) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v, digits) for v in value]
    return str(value)


def plan_summary(plan: Any, absent_reason: str = "no planning cycle yet") -> dict[str, Any]:
    """The fields of an InterceptPlan / NoPlan an operator reads: always the same object (api.schemas.PlanSummary),
    ``valid: false`` with ``absent_reason`` and null fields when there is no plan, never null itself."""
    if plan is None:
        return PlanSummary(valid=False, reasons=[absent_reason]).model_dump()
    d = {k: to_jsonable(getattr(plan, k, None)) for k in _PLAN_KEYS}
    d["valid"] = bool(d["valid"])
    d["reasons"] = [str(r) for r in (d["reasons"] or [])]
    return d


_PLAN_KEYS = tuple(PlanSummary.model_fields)


def stats_dict(stats: SessionStats) -> dict[str, Any]:
    d = to_jsonable(stats)
    trials = max(stats.trials, 0)
    d["hit_rate"] = stats.hits / trials if trials else None
    d["return_rate"] = stats.returns / trials if trials else None
    return d


def metrics_dict(metrics: LoopMetrics) -> dict[str, Any]:
    return to_jsonable(metrics)


def snapshot_to_state(snap: Snapshot) -> dict[str, Any]:
    """The latest snapshot for GET /api/state: ball estimate, prediction, plans, swing, targets, stats, metrics."""
    ball = None
    if snap.ball is not None:
        b = snap.ball
        sigma = None if b.P_pos is None else np.sqrt(np.clip(np.diag(np.asarray(b.P_pos, float)), 0, None))
        ball = {
            "p_world": to_jsonable(b.p_world), "v_world": to_jsonable(b.v_world), "P_pos": to_jsonable(b.P_pos, 8),
            "sigma_pos_m": to_jsonable(sigma), "confidence": to_jsonable(b.confidence),
            "n_measured": int(np.asarray(b.measured_world).reshape(-1, 3).shape[0]),
            "n_rejected": int(np.asarray(b.rejected_world).reshape(-1, 3).shape[0]),
            "mahalanobis_sq": to_jsonable(b.mahalanobis_sq), "mahalanobis_t_s": to_jsonable(b.mahalanobis_t_s),
            "mahalanobis_accepted": [bool(x) for x in b.mahalanobis_accepted], "truth_world": to_jsonable(b.truth_world),
        }  # fmt: skip
    pred = None
    if snap.prediction is not None:
        p = snap.prediction
        pred = {
            "landing_world": to_jsonable(p.landing_world), "landing_t_s": to_jsonable(p.landing_t_s),
            "crossings_world": to_jsonable(p.crossings_world), "hit_height_m": to_jsonable(p.hit_height_m),
            "export_ok": bool(p.export_ok), "export_reasons": list(p.export_reasons),
            "trajectory_world": to_jsonable(np.asarray(p.trajectory_world)[::4], 3),
        }  # fmt: skip
    return {
        "seq": snap.seq, "t_s": to_jsonable(snap.t_s), "wall_time_s": to_jsonable(snap.wall_time_s, 3),
        "state": snap.state.value, "backend": snap.backend, "realtime": snap.realtime,
        "ball": ball, "prediction": pred,
        "plan": plan_summary(snap.plans.current), "fallback_plan": plan_summary(snap.plans.fallback, "no fallback plan"),
        "swing": {"phase": snap.swing.phase, "progress": to_jsonable(snap.swing.progress),
                  "events": to_jsonable(snap.swing.events[-10:])},
        "targets": to_jsonable(snap.targets), "robot": None if snap.robot is None else {
            "q_joints": to_jsonable(snap.robot.q_joints), "T_world_pelvis": to_jsonable(snap.robot.T_world_pelvis),
            "feet_planted": [{"side": side, "p_world": list(p), "yaw_rad": yaw} for side, p, yaw in snap.robot.feet_planted],
            "feet_planned": [{"side": side, "p_world": list(p)} for side, p in snap.robot.feet_planned]},
        "stats": stats_dict(snap.stats), "metrics": metrics_dict(snap.metrics), "params": to_jsonable(snap.params, 6),
        "errors": list(snap.errors), "recording_path": snap.recording_path,
    }  # fmt: skip


D2_RECENT = 20  # measurements per telemetry frame: 60 Hz of measurements over > 0.3 s, several frames' worth


def snapshot_to_telemetry(snap: Snapshot) -> dict[str, Any]:
    """A compact frame for the dashboard: timing, ball, plan, phase, Mahalanobis distances, rates, stats.

    rates are on the runtime clock, wall_rates on the wall clock; missed marks a loop paced to the
    wall clock that runs more than 10 % below its target there; compute_p99 is per loop [ms]; d2 is the newest
    measurement's Mahalanobis d^2 and d2_recent the last D2_RECENT measurements as [t_s, d^2, accepted]
    (the dashboard plots each once, accepted and gated apart, so nothing is held between measurements)."""
    b, m = snap.ball, snap.metrics
    plan = snap.plans.current
    d2 = None if b is None or len(np.asarray(b.mahalanobis_sq)) == 0 else np.asarray(b.mahalanobis_sq)[-1]
    recent = []
    if b is not None and len(b.mahalanobis_t_s) == len(b.mahalanobis_sq) == len(b.mahalanobis_accepted):
        for t_m, d2_m, ok in list(zip(b.mahalanobis_t_s, b.mahalanobis_sq, b.mahalanobis_accepted))[-D2_RECENT:]:
            if np.isfinite(t_m) and np.isfinite(d2_m):
                recent.append([round(float(t_m), 4), round(float(d2_m), 3), bool(ok)])
    return {
        "seq": snap.seq, "t": to_jsonable(snap.t_s, 3), "wall": to_jsonable(snap.wall_time_s, 3),
        "state": snap.state.value, "phase": snap.swing.phase,
        "p": None if b is None else to_jsonable(b.p_world, 3),
        "d2": to_jsonable(d2, 3), "d2_recent": recent,
        "gate_d2": to_jsonable(_gate_threshold(snap.params), 3),
        "plan": None if plan is None or not getattr(plan, "valid", False) else {
            "t_hit": to_jsonable(plan.t_hit_s, 3), "p_hit": to_jsonable(plan.p_world_hit, 3)},
        "lat_med": to_jsonable(m.latency_ms_median, 2), "lat_p99": to_jsonable(m.latency_ms_p99, 2),
        "rates": to_jsonable(m.rates_hz, 1), "targets": to_jsonable(m.targets_hz, 1), "rtf": to_jsonable(m.real_time_factor, 3),
        "wall_rates": to_jsonable(m.wall_rates_hz, 1), "compute_p99": to_jsonable(m.compute_ms_p99, 2),
        "missed": dict(m.missed_period), "paced": bool(m.paced),
        "stats": stats_dict(snap.stats),
    }  # fmt: skip


def _gate_threshold(params: dict[str, Any]) -> float | None:
    """The EKF's chi-square gate (3 dof) at the live gate confidence, for the dashboard's line."""
    conf = params.get("gate_confidence")
    if not isinstance(conf, (int, float)) or not 0.0 < conf < 1.0:
        return None
    from pipeline.estimation.ekf import chi2_gate_threshold

    return chi2_gate_threshold(float(conf), 3)
