"""Pure builders of the recorded MCAP payloads: pipeline objects in, JSON-ready dicts out (no IO, no runtime state).

One function per channel, so what a recording holds is read in one place and tested without a
runtime; the runtime only decides when to write them.
"""
from __future__ import annotations

from typing import Any

from pipeline.core import plan_summary


def detection_payload(frame_id: int, p_world, R_world, status: str, frame_t_s: float) -> dict[str, Any]:
    """/perception/detection: one 3D measurement [m], [m^2] and the filter's verdict on it."""
    return {"frame_id": frame_id, "p_world": p_world, "R_world": R_world, "status": status, "frame_t_s": frame_t_s}


def dropped_detection_payload(frame_id: int, why: str) -> dict[str, Any]:
    """/perception/detection: a measurement that never reached the filter."""
    return {"frame_id": frame_id, "status": f"dropped: {why}"}


def ekf_payload(step) -> dict[str, Any]:
    """/ekf/state: the filter's state after one step (pipeline.estimation.ekf.FilterStep)."""
    est = step.estimate
    return {"x": None if est is None else est.x, "P": None if est is None else est.P,
            "confidence": 0.0 if est is None else est.confidence, "reason": step.reason,
            "mahalanobis_sq": step.mahalanobis_sq, "track_id": -1 if est is None else est.track_id}  # fmt: skip


def prediction_payload(prediction, export, max_points: int = 20) -> dict[str, Any]:
    """/prediction: the rollout thinned to about max_points points, its crossings, landing and export verdict."""
    step = max(1, len(prediction.p_world) // max_points)
    landing = prediction.landing
    return {"trajectory_world": prediction.p_world[::step], "crossings": [c.p_world for c in prediction.crossings],
            "landing_world": None if landing is None else landing.p_world,
            "landing_t_s": None if landing is None else landing.t_s,
            "export_ok": bool(export.ok), "export_reasons": list(export.reasons)}  # fmt: skip


def plan_payload(current, fallback) -> dict[str, Any]:
    """/plan: the active and the fallback interception plans."""
    return {"current": plan_summary(current), "fallback": plan_summary(fallback)}


def robot_payload(robot) -> dict[str, Any]:
    """/robot/state: joints (29,) [rad] and the pelvis and camera poses (4, 4)."""
    return {"q_joints": robot.q_joints, "T_world_pelvis": robot.T_world_pelvis, "T_world_camera": robot.T_world_camera}


def metrics_payload(metrics) -> dict[str, Any]:
    """/metrics: loop rates on the runtime and the wall clock [Hz], jitter [ms], compute p99 per loop [ms], the
    missed-period flags, counters and frame-to-command latency [ms]."""
    return {"rates_hz": metrics.rates_hz, "wall_rates_hz": metrics.wall_rates_hz, "jitter_ms": metrics.jitter_ms,
            "compute_ms_p99": metrics.compute_ms_p99, "missed_period": metrics.missed_period, "paced": metrics.paced,
            "counters": metrics.counters, "latency_ms_median": metrics.latency_ms_median,
            "latency_ms_p99": metrics.latency_ms_p99}  # fmt: skip


def swing_event_payload(event) -> dict[str, Any]:
    """/swing/events: one phase transition of the swing state machine."""
    return {"from_phase": event.from_phase.name, "to_phase": event.to_phase.name, "reason": event.reason}


def planner_payload(message, latency_ms: float | None) -> dict[str, Any]:
    """/sonic/planner: the planner message as sent to SONIC, with the frame-to-command latency [ms] it closes."""
    return {"mode": message.mode, "movement": message.movement, "facing": message.facing, "speed": message.speed,
            "height": message.height, "vr_position": message.vr_position, "vr_orientation": message.vr_orientation,
            "latency_ms": latency_ms}  # fmt: skip


TRIAL_KEYS = ("index", "outcome", "hit", "returned", "reason", "launch", "timed_out")


def trial_payload(event: dict[str, Any]) -> dict[str, Any]:
    """/trials: a trial's outcome event from the simulation's referee."""
    return {k: event[k] for k in TRIAL_KEYS}


def session_payload(event: str, state: str, detail: str) -> dict[str, Any]:
    """/session: a session event (state change, backend switch, launch, ...) and the state after it."""
    return {"event": event, "state": state, "detail": detail}
