"""What-if by replay: a session's recorded measurements through estimator, prediction, planner and swing machine.

For each ball (see ``whatif.recorded_balls``) a fresh ``PipelineCore`` with the changed
parameters is fed what the runtime's own loops were fed, in the recorded order: every accepted
or gated measurement at its capture time (``/perception/detection``: p_world, R_world,
frame_t_s), a planning cycle at each recorded ``/plan`` time and a command cycle at each
``/sonic/planner`` time, with the pelvis pose recorded nearest each (``/robot/state``). The
robot's motion is the recorded one (open loop: a different plan would have moved it
differently), so this answers "what would the planner have sent", not "would it have hit":
that is the resimulation's question (``whatif.resimulate``).

Per ball the plan compared is the one at commit (the swing's entry into COCK), else the last
valid plan: contact time t_hit and point p_hit, base goal, commit time. The same replay with the
session's own parameters is run too; its distance from what was sent says how faithful the
replay is (rate and thread timing differ slightly from the live loops).
"""
from __future__ import annotations

import bisect
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from cyboracket_console.whatif import WhatIfError, WhatIfReport, params_at, recorded_balls, session_setup

COMMIT_PHASE = "COCK"  # the swing is committed when it leaves APPROACH for the backswing


@dataclass(frozen=True, kw_only=True)
class PlanSummary:
    """The plan of one ball: t_hit [s], p_hit (3,) [m], base goal (3,) [m], commit time [s] (None: no commit)."""

    valid: bool
    t_hit_s: float | None = None
    p_world_hit: list[float] | None = None
    p_world_base_des: list[float] | None = None
    t_commit_s: float | None = None
    reason: str | None = None  # why there was never a valid plan

    @classmethod
    def from_plans(cls, plans: list[tuple[float, dict]], t_commit_s: float | None, last_reason: str | None) -> PlanSummary:
        """plans: (t [s], plan_summary dict) of the valid plans of a ball, in time order."""
        if not plans:
            return cls(valid=False, t_commit_s=t_commit_s, reason=last_reason)
        chosen = plans[-1][1]
        if t_commit_s is not None:
            before = [p for t, p in plans if t <= t_commit_s + 1e-9]
            chosen = before[-1] if before else plans[0][1]
        return cls(valid=True, t_hit_s=_f(chosen.get("t_hit_s")), p_world_hit=_v(chosen.get("p_world_hit")),
                   p_world_base_des=_v(chosen.get("p_world_base_des")), t_commit_s=t_commit_s)  # fmt: skip


def _f(x: Any) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


def _v(x: Any) -> list[float] | None:
    if x is None:
        return None
    a = np.asarray([np.nan if v is None else v for v in np.asarray(x, dtype=object).reshape(-1)], dtype=float)
    return [float(v) for v in a[:3]] if a.size >= 3 and np.all(np.isfinite(a[:3])) else None


def _dist(a: list[float] | None, b: list[float] | None) -> float | None:
    return None if a is None or b is None else float(np.linalg.norm(np.subtract(a, b)))


def _diff(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else float(a - b)


def sent_plan(recording, t0_s: float, t1_s: float) -> PlanSummary:
    """What the live session planned for the ball in [t0, t1): from /plan and /swing/events."""
    plans, last_reason = [], None
    for m in recording.channels.get("/plan", []):
        if t0_s <= m.t_s < t1_s:
            cur = m.data.get("current") or {}
            if cur.get("valid"):
                plans.append((m.t_s, cur))
            elif cur.get("reasons"):
                last_reason = str(cur["reasons"][0])
    commits = [e.t_s for e in recording.swing_events() if t0_s <= e.t_s < t1_s and e.to_phase == COMMIT_PHASE]
    return PlanSummary.from_plans(plans, commits[0] if commits else None, last_reason)


class _Poses:
    """The recorded pelvis pose nearest a time."""

    def __init__(self, recording) -> None:
        msgs = [m for m in recording.channels.get("/robot/state", []) if m.data.get("T_world_pelvis") is not None]
        self._t = [m.t_s for m in msgs]
        self._T = [np.asarray(m.data["T_world_pelvis"], dtype=float).reshape(4, 4) for m in msgs]

    def at(self, t_s: float) -> np.ndarray | None:
        if not self._t:
            return None
        i = bisect.bisect_left(self._t, t_s)
        j = min((k for k in (i - 1, i) if 0 <= k < len(self._t)), key=lambda k: abs(self._t[k] - t_s))
        return self._T[j]


def _timeline(recording, t0_s: float, t1_s: float) -> list[tuple[float, int, Any]]:
    """(loop time [s], order, item) of the ball's measurements (0), planning (1) and command (2) cycles."""
    events: list[tuple[float, int, Any]] = []
    for m in recording.channels.get("/perception/detection", []):
        d = m.data
        if t0_s <= m.t_s < t1_s and d.get("p_world") is not None and d.get("R_world") is not None:
            p = np.asarray(d["p_world"], dtype=float)
            R = np.asarray(d["R_world"], dtype=float).reshape(3, 3)
            if np.all(np.isfinite(p)) and np.all(np.isfinite(R)):
                events.append((m.t_s, 0, (float(d.get("frame_t_s", m.t_s)), p, R)))
    plan_times = [m.t_s for m in recording.channels.get("/plan", []) if t0_s <= m.t_s < t1_s]
    cmd_times = [m.t_s for m in recording.channels.get("/sonic/planner", []) if t0_s <= m.t_s < t1_s] or plan_times
    events += [(t, 1, None) for t in plan_times] + [(t, 2, None) for t in cmd_times]
    events.sort(key=lambda e: (e[0], e[1]))
    return events


def replay_ball(recording, poses: _Poses, t0_s: float, t1_s: float, config, reach) -> PlanSummary:
    """One ball's recorded inputs through a fresh core with `config`; the plan it would have sent."""
    from pipeline.core import PipelineCore, plan_summary

    core = PipelineCore(config, reach)
    plans: list[tuple[float, dict]] = []
    t_commit, last_reason = None, None
    for t, kind, item in _timeline(recording, t0_s, t1_s):
        if kind == 0:
            t_meas, p, R = item
            core.perceive(t_meas, p, R)
            continue
        T = poses.at(t)
        if T is None:
            continue
        if kind == 1:
            summary = plan_summary(core.plan(t, T).plan)
            if summary.get("valid"):
                plans.append((t, summary))
            elif summary.get("reasons"):
                last_reason = str(summary["reasons"][0])
        else:
            for ev in core.command(t, T).events:
                if t_commit is None and ev.to_phase.name == COMMIT_PHASE:
                    t_commit = float(ev.t_s)
    return PlanSummary.from_plans(plans, t_commit, last_reason)


def compare(sent: PlanSummary, replayed: PlanSummary) -> dict[str, Any]:
    """Differences of a replayed plan from the sent one: dt_hit [s], |dp_hit| [m], |dbase| [m], dt_commit [s]."""
    return {"dt_hit_s": _diff(replayed.t_hit_s, sent.t_hit_s), "dp_hit_m": _dist(replayed.p_world_hit, sent.p_world_hit),
            "dbase_m": _dist(replayed.p_world_base_des, sent.p_world_base_des),
            "dt_commit_s": _diff(replayed.t_commit_s, sent.t_commit_s),
            "validity": "same" if sent.valid == replayed.valid else ("gained a plan" if replayed.valid else "lost the plan")}  # fmt: skip


def replay_plans(recording, changes: dict[str, float], *, max_balls: int | None = None, registry=None,
                 reach=None) -> WhatIfReport:  # fmt: skip
    """Every ball's plan as sent, replayed with the session's parameters and with `changes`.

    reach: the racket's reach region (None: sampled from the G1 kinematics, as the runtime does).
    """
    from cyboracket_console.params import DEFAULT_REGISTRY
    from pipeline.config import PipelineConfig

    registry = registry or DEFAULT_REGISTRY
    start, _ = session_setup(recording)
    balls = recorded_balls(recording)
    balls = balls[:max_balls] if max_balls else balls
    if not balls:
        raise WhatIfError(f"{recording.path} has no measured balls to replay")
    if reach is None:
        reach = _g1_reach()
    poses = _Poses(recording)
    rows = []
    for ball in balls:
        base_cfg = registry.apply(PipelineConfig(), params_at(recording, ball.t_start_s, start, registry))
        new_cfg = registry.apply(base_cfg, changes)
        sent = sent_plan(recording, ball.t_start_s, ball.t_end_s)
        same = replay_ball(recording, poses, ball.t_start_s, ball.t_end_s, base_cfg, reach)
        new = replay_ball(recording, poses, ball.t_start_s, ball.t_end_s, new_cfg, reach)
        rows.append({"index": ball.index, "recorded": None if ball.outcome is None else ball.outcome.get("outcome"),
                     "sent": asdict(sent), "replayed": asdict(same), "changed": asdict(new),
                     "diff": compare(sent, new), "replay_error": compare(sent, same)})  # fmt: skip
    valid = [r for r in rows if r["sent"]["valid"] and r["changed"]["valid"]]
    shifts = [abs(r["diff"]["dt_hit_s"]) for r in valid if r["diff"]["dt_hit_s"] is not None]
    errors = [r["replay_error"]["dp_hit_m"] for r in rows if r["replay_error"]["dp_hit_m"] is not None]
    summary = {"balls": len(rows), "plans_sent": sum(r["sent"]["valid"] for r in rows),
               "plans_changed": sum(r["changed"]["valid"] for r in rows),
               "median_abs_dt_hit_s": float(np.median(shifts)) if shifts else None,
               "median_replay_error_m": float(np.median(errors)) if errors else None}  # fmt: skip
    notes = ["open loop: the robot moves as recorded, so this says what the planner would have sent, not the outcome"]
    if start is None:
        notes.append("the recording has no parameter set at its start: the defaults plus its recorded changes assumed")
    return WhatIfReport(mode="replay", file=str(recording.path), changes=dict(changes), setup={}, balls=rows,
                        summary=summary, notes=notes)  # fmt: skip


def _g1_reach(g1_mjcf: str | None = None):
    """The racket's reach region of the G1 model the runtime resolves (as the G1 backend builds it)."""
    from pipeline.core import racket_reach_region
    from pipeline.kinematics.g1 import G1Kinematics
    from sim.g1_model import resolve_g1_mjcf

    return racket_reach_region(G1Kinematics.from_mjcf(resolve_g1_mjcf(g1_mjcf).path))


def _ms(x: float | None) -> str:
    return "-" if x is None else f"{x * 1e3:+.0f}"


def _cm(x: float | None) -> str:
    return "-" if x is None else f"{x * 1e2:.1f}"


def plan_table(report: WhatIfReport) -> str:
    """Per ball: the sent contact time and what the changes would have sent, and the differences."""
    from cyboracket_console.whatif import _changes_text

    lines = [f"what if {_changes_text(report.changes)}: {report.file}, {len(report.balls)} ball(s) replayed "
             "through estimator, prediction and planner",
             f"{'ball':>4} {'recorded':<16} {'sent t_hit':>10} {'what-if t_hit':>13} {'dt_hit ms':>9} {'dp_hit cm':>9} "
             f"{'dbase cm':>8} {'dcommit ms':>10}  plan"]  # fmt: skip
    for r in report.balls:
        s, c, d = r["sent"], r["changed"], r["diff"]
        t_s = "-" if s["t_hit_s"] is None else f"{s['t_hit_s']:.3f}"
        t_c = "-" if c["t_hit_s"] is None else f"{c['t_hit_s']:.3f}"
        why = d["validity"] if d["validity"] != "same" else ("no plan: " + (c["reason"] or "?") if not c["valid"] else "")
        lines.append(f"{r['index']:>4} {r['recorded'] or '-':<16} {t_s:>10} {t_c:>13} {_ms(d['dt_hit_s']):>9} "
                     f"{_cm(d['dp_hit_m']):>9} {_cm(d['dbase_m']):>8} {_ms(d['dt_commit_s']):>10}  {why[:60]}")  # fmt: skip
    s = report.summary
    lines.append(f"plans: {s['plans_sent']} sent -> {s['plans_changed']} with the changes, over {s['balls']} ball(s)")
    if s["median_replay_error_m"] is not None:
        lines.append(f"replay fidelity: with the session's own parameters the replayed contact point lies "
                     f"{s['median_replay_error_m'] * 1e2:.1f} cm (median) from the sent one")  # fmt: skip
    lines += [f"note: {n}" for n in report.notes]
    return "\n".join(lines)
