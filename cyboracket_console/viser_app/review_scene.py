"""Review of the whole scene: what the pipeline believed at a recorded instant, rebuilt from the MCAP.

``RecordedScene(recording).snapshot_at(t_s, live)`` turns the recorded channels into a
Snapshot the console's scene draws as it draws a live one: the robot (``/robot/state``), the
measurements of the current ball up to the cursor, accepted and gated (``/perception/detection``),
the EKF estimate with its covariance (``/ekf/state``), the predicted trajectory with landing and
hit-plane crossings (``/prediction``), the plan and the fallback (``/plan``), and the outcomes
decided so far (``/trials``). The wrist and head targets and the camera image are not in the
recording's scene channels at full rate, so review draws none (nothing live is drawn instead).

``review_plot(recording)`` draws what matters over the session under the phase strip: the
current plan's contact time and point against the final plan of its ball, the position
covariance, and each measurement's Mahalanobis distance against the gate.
"""
from __future__ import annotations

import bisect
import math
from types import SimpleNamespace
from typing import Any

import numpy as np

from cyboracket_console.runtime.snapshot import BallView, PlanView, PredictionView, RobotView, SessionStats, SwingView

REJECTED_STATUSES = ("gated", "reset", "invalid")  # pipeline.estimation.ekf.FilterStep reasons of an unused point
MEASUREMENT_MEMORY_S = 1.5  # measurements older than this before the cursor are not drawn [s]
NEAREST_WITHIN_S = 0.25  # a recorded estimate / prediction / plan older than this is not shown at the cursor [s]


def _arr(x: Any, shape: tuple[int, ...] | None = None) -> np.ndarray | None:
    if x is None:
        return None
    a = np.asarray([np.nan if v is None else v for v in np.asarray(x, dtype=object).reshape(-1)], dtype=float)
    if shape is not None:
        if a.size != int(np.prod(shape)):
            return None
        a = a.reshape(shape)
    return a if np.all(np.isfinite(a)) else None


class _Channel:
    """One channel's messages with their times, for 'the latest message at or before t'."""

    def __init__(self, messages: list) -> None:
        self.messages = messages
        self.t = [m.t_s for m in messages]

    def latest(self, t_s: float, within_s: float = math.inf):
        i = bisect.bisect_right(self.t, t_s + 1e-9) - 1
        if i < 0 or t_s - self.t[i] > within_s:
            return None
        return self.messages[i]

    def between(self, t0_s: float, t1_s: float) -> list:
        return self.messages[bisect.bisect_left(self.t, t0_s) : bisect.bisect_right(self.t, t1_s + 1e-9)]


def _plan_view(summary: dict | None) -> Any:
    """A recorded plan summary (pipeline.core.plan_summary) as the attributes the scene reads."""
    if not summary:
        return None
    return SimpleNamespace(valid=bool(summary.get("valid")), is_fallback=bool(summary.get("is_fallback")),
                           p_world_base_des=_arr(summary.get("p_world_base_des"), (3,)),
                           psi_des_rad=float(summary.get("psi_des_rad") or 0.0), p_world_hit=_arr(summary.get("p_world_hit"), (3,)),
                           t_hit_s=summary.get("t_hit_s"), reasons=tuple(summary.get("reasons") or ()))  # fmt: skip


class RecordedScene:
    """A recording indexed for drawing its scene at any instant."""

    def __init__(self, recording) -> None:
        self.recording = recording
        ch = recording.channels
        self.robot = _Channel(ch.get("/robot/state", []))
        self.detections = _Channel([m for m in ch.get("/perception/detection", []) if m.data.get("p_world") is not None])
        self.ekf = _Channel(ch.get("/ekf/state", []))
        self.prediction = _Channel(ch.get("/prediction", []))
        self.plan = _Channel(ch.get("/plan", []))
        self.trials = _Channel(ch.get("/trials", []))
        self.launches = [m.t_s for m in ch.get("/session", []) if m.data.get("event") == "launch"]
        from cyboracket_console.whatif import session_setup

        self._start_params, _ = session_setup(recording)

    def hit_height_at(self, t_s: float) -> float:
        from cyboracket_console.whatif import params_at

        return float(params_at(self.recording, t_s, self._start_params)["hit_height"])

    def ball_start_at(self, t_s: float) -> float:
        """When the ball in flight at t_s was launched (the session start without launch events) [s]."""
        i = bisect.bisect_right(self.launches, t_s + 1e-9) - 1
        return self.launches[i] if i >= 0 else -math.inf

    def snapshot_at(self, t_s: float, live: Any):
        """The scene at t_s as recorded, in a Snapshot (live: the live snapshot, for the fields review keeps live)."""
        import dataclasses

        robot = None
        m = self.robot.latest(t_s)
        if m is not None:
            q, T, Tc = _arr(m.data.get("q_joints")), _arr(m.data.get("T_world_pelvis"), (4, 4)), _arr(m.data.get("T_world_camera"), (4, 4))
            if q is not None and T is not None:
                robot = RobotView(q_joints=q, T_world_pelvis=T, T_world_camera=Tc if Tc is not None else np.full((4, 4), np.nan))
        t_from = max(self.ball_start_at(t_s), t_s - MEASUREMENT_MEMORY_S)
        accepted, rejected = [], []
        for d in self.detections.between(t_from, t_s):
            p = _arr(d.data.get("p_world"), (3,))
            if p is not None:
                (rejected if d.data.get("status") in REJECTED_STATUSES else accepted).append(p)
        p = v = P = None
        e = self.ekf.latest(t_s, NEAREST_WITHIN_S)
        if e is not None and e.t_s >= t_from and e.data.get("x") is not None:
            x = _arr(e.data["x"])
            n = 0 if x is None else len(x)
            Pf = _arr(e.data.get("P"), (n, n)) if n else None
            if x is not None and n >= 6:
                p, v = x[:3], x[3:6]
                P = None if Pf is None else Pf[:3, :3]
        ball = BallView(measured_world=np.array(accepted).reshape(-1, 3), rejected_world=np.array(rejected).reshape(-1, 3),
                        p_world=p, v_world=v, P_pos=P, confidence=float(e.data.get("confidence") or 0.0) if e else 0.0,
                        mahalanobis_sq=np.zeros(0), truth_world=None)  # fmt: skip
        prediction = None
        pm = self.prediction.latest(t_s, NEAREST_WITHIN_S)
        if pm is not None and pm.t_s >= t_from:
            d = pm.data
            traj = _arr(d.get("trajectory_world"))
            prediction = PredictionView(
                trajectory_world=np.zeros((0, 3)) if traj is None else traj.reshape(-1, 3),
                landing_world=_arr(d.get("landing_world"), (3,)), landing_t_s=d.get("landing_t_s"),
                crossings_world=np.array([c for c in (_arr(c, (3,)) for c in d.get("crossings") or []) if c is not None]).reshape(-1, 3),
                hit_height_m=self.hit_height_at(t_s), export_ok=bool(d.get("export_ok")),
                export_reasons=tuple(d.get("export_reasons") or ()))  # fmt: skip
        plans = PlanView(current=None, fallback=None)
        lm = self.plan.latest(t_s, NEAREST_WITHIN_S)
        if lm is not None and lm.t_s >= t_from:
            plans = PlanView(current=_plan_view(lm.data.get("current")), fallback=_plan_view(lm.data.get("fallback")))
        decided = [m for m in self.trials.messages if m.t_s <= t_s + 1e-9]
        stats = SessionStats(trials=len(decided), hits=sum(bool(m.data.get("hit")) for m in decided),
                             returns=sum(bool(m.data.get("returned")) for m in decided),
                             last_outcome=dict(decided[-1].data) if decided else None)  # fmt: skip
        return dataclasses.replace(live, t_s=float(t_s), robot=robot, ball=ball, prediction=prediction, plans=plans,
                                   targets=None, camera=None, stats=stats,
                                   swing=SwingView(phase=live.swing.phase, progress=0.0, events=()))  # fmt: skip

    # --- the plot under the strip -------------------------------------------------------------------
    def series(self, gate_confidence: float = 0.997) -> dict[str, Any]:
        """Time series for the plot: plan error vs the ball's final plan, covariance, d^2 vs the gate."""
        from pipeline.estimation.ekf import chi2_gate_threshold

        plans = [(m.t_s, m.data.get("current") or {}) for m in self.plan.messages]
        valid = [(t, c) for t, c in plans if c.get("valid") and c.get("t_hit_s") is not None]
        final: dict[float, tuple[float, np.ndarray | None]] = {}
        for t, c in valid:  # the last valid plan of each ball is its final one
            final[self.ball_start_at(t)] = (float(c["t_hit_s"]), _arr(c.get("p_world_hit"), (3,)))
        t_plan, dt_hit_ms, dp_hit_cm = [], [], []
        for t, c in valid:
            t_fin, p_fin = final[self.ball_start_at(t)]
            p = _arr(c.get("p_world_hit"), (3,))
            t_plan.append(t)
            dt_hit_ms.append(1e3 * (float(c["t_hit_s"]) - t_fin))
            dp_hit_cm.append(np.nan if p is None or p_fin is None else 1e2 * float(np.linalg.norm(p - p_fin)))
        t_cov, sigma_cm = [], []
        for m in self.ekf.messages:
            flat = _arr(m.data.get("P"))  # (n, n) nested or flat, as recorded
            if flat is None:
                continue
            n = int(round(math.sqrt(flat.size)))
            Pf = flat.reshape(n, n) if n * n == flat.size else None
            if Pf is not None and n >= 3:
                if t_cov and m.t_s - t_cov[-1] > 0.3:  # no estimate in between (a new ball): break the line
                    t_cov.append(0.5 * (m.t_s + t_cov[-1]))
                    sigma_cm.append(np.nan)
                t_cov.append(m.t_s)
                sigma_cm.append(1e2 * math.sqrt(max(float(np.trace(Pf[:3, :3])), 0.0)))
        t_d2, d2, gated = [], [], []
        for m in self.ekf.messages:
            value = m.data.get("mahalanobis_sq")
            if value is not None and math.isfinite(float(value)):
                t_d2.append(m.t_s)
                d2.append(float(value))
                gated.append(m.data.get("reason") in REJECTED_STATUSES)
        return {"t_plan": np.array(t_plan), "dt_hit_ms": np.array(dt_hit_ms), "dp_hit_cm": np.array(dp_hit_cm),
                "t_cov": np.array(t_cov), "sigma_cm": np.array(sigma_cm), "t_d2": np.array(t_d2), "d2": np.array(d2),
                "gated": np.array(gated, dtype=bool), "gate": chi2_gate_threshold(gate_confidence)}  # fmt: skip


def review_plot(scene: RecordedScene, t_range_s: tuple[float, float], width_px: int = 480, height_px: int = 300,
                gate_confidence: float = 0.997) -> tuple[np.ndarray, tuple[float, float]]:  # fmt: skip
    """The session over time: plan vs final, sqrt(tr P_pos), d^2 and the gate.

    Returns (RGB image (height, width, 3) uint8, the time axis' (left, right) extent as fractions of the width)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    s = scene.series(gate_confidence)
    fig = Figure(figsize=(width_px / 100, height_px / 100), dpi=100, facecolor="#1f2125")
    canvas = FigureCanvasAgg(fig)  # off-screen: never a GUI backend in the console's thread
    axes = fig.subplots(3, 1, sharex=True)
    for ax in axes:
        ax.set_facecolor("#26282d")
        ax.tick_params(colors="#c8c8c8", labelsize=6)
        for spine in ax.spines.values():
            spine.set_color("#555")
        ax.grid(color="#3a3d44", linewidth=0.5)
    a0, a1, a2 = axes
    a0.plot(s["t_plan"], s["dt_hit_ms"], ".", ms=2, color="#00d2ff", label="t_hit - final [ms]")
    a0.plot(s["t_plan"], s["dp_hit_cm"], ".", ms=2, color="#ffb000", label="|p_hit - final| [cm]")
    a0.axhline(0.0, color="#888", linewidth=0.6)
    a0.set_title("plan vs the ball's final plan", fontsize=7, color="#e0e0e0", pad=2)
    a0.legend(fontsize=5, loc="upper right", facecolor="#26282d", labelcolor="#e0e0e0", framealpha=0.8)
    a1.plot(s["t_cov"], s["sigma_cm"], "-", linewidth=0.8, color="#ff9600")
    a1.set_title("EKF position sigma sqrt(tr P) [cm]", fontsize=7, color="#e0e0e0", pad=2)
    ok, bad = ~s["gated"], s["gated"]
    a2.plot(s["t_d2"][ok], s["d2"][ok], ".", ms=2, color="#14e63c", label="accepted")
    a2.plot(s["t_d2"][bad], s["d2"][bad], "x", ms=3, color="#f01e1e", label="gated")
    a2.axhline(s["gate"], color="#f0f0f0", linewidth=0.8, linestyle="--", label=f"gate {s['gate']:.2f}")
    a2.set_title("Mahalanobis d^2 of each measurement", fontsize=7, color="#e0e0e0", pad=2)
    a2.legend(fontsize=5, loc="upper right", facecolor="#26282d", labelcolor="#e0e0e0", framealpha=0.8, ncol=3)
    if t_range_s[1] > t_range_s[0]:
        a2.set_xlim(*t_range_s)
    a2.set_xlabel("t [s]", fontsize=6, color="#c8c8c8", labelpad=1)
    fig.subplots_adjust(left=0.09, right=0.99, top=0.95, bottom=0.09, hspace=0.45)
    canvas.draw()
    img = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    scene_x = (axes[2].get_position().x0, axes[2].get_position().x1)  # the time axis' extent in figure fractions
    return img, scene_x


def with_cursor(img: np.ndarray, axis_x: tuple[float, float], t_range_s: tuple[float, float], t_s: float) -> np.ndarray:
    """A copy of the plot with a white cursor line at t_s."""
    out = img.copy()
    t0, t1 = t_range_s
    frac = 0.0 if t1 <= t0 else min(max((t_s - t0) / (t1 - t0), 0.0), 1.0)
    x = int(round((axis_x[0] + frac * (axis_x[1] - axis_x[0])) * (out.shape[1] - 1)))
    out[:, max(x - 1, 0) : x + 1] = 255
    return out
