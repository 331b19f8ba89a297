"""Per-ball outcome in the console: a label in the 3D scene where the ball ended, and the recent-balls list.

The referee's outcome event (the snapshot's ``stats.last_outcome``) says what happened to a ball
("return", "into_net", "late", ...). The scene shows it as a label at the landing point (a hit
that came down), the contact point (a hit that never landed), or, for a miss, at the contact
point the pipeline last planned (else the last estimate), with the pipeline's own words for why
there was no plan when it had none ("no valid plan: t_hit - now = 0.08 s outside the reaction
window"). Per-ball overlays (the measured and gated points of a finished ball) are hidden once
its outcome is known, so the next ball starts on a clean court.

Everything here runs on the console's scene thread (display state only, never pipeline state).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

LABEL_LIFT_M = 0.25  # the label floats this far above its anchor [m] so the ball and court stay visible
MAX_LABEL_CHARS = 96  # one line in the scene; the recent-balls list has the whole reason
RECENT_BALLS = 8

# The referee's outcome names (sim/referee.py MISS_REASONS, plus "return" and "hit") in the operator's words.
OUTCOME_WORDS = {
    "return": "return", "hit": "hit", "into_net": "net", "out": "out", "late": "late",
    "swung_and_missed": "swung and missed", "no_valid_plan": "no valid plan",
}  # fmt: skip
OUTCOME_MEANING = {
    "return": "hit, cleared the net, landed in the opponent's singles court",
    "hit": "racket contact (no return decided)",
    "into_net": "hit, but into the net or down on the robot's side",
    "out": "hit, cleared the net, landed outside (or never landed)",
    "late": "a valid plan existed but the swing did not start before the ball passed the robot",
    "swung_and_missed": "the swing started in time, no racket contact",
    "no_valid_plan": "the pipeline never had a valid interception plan",
}  # fmt: skip
# Colours [RGB] of the list's outcome word: green return, amber hit but no return, red miss.
OUTCOME_COLOURS = {"return": (60, 200, 90), "hit": (240, 190, 40), "into_net": (240, 190, 40), "out": (240, 190, 40)}
MISS_COLOUR = (240, 70, 60)


def outcome_name(ev: dict[str, Any]) -> str:
    """The outcome's name from a referee event: its "outcome" field, else derived from hit / returned / reason."""
    name = ev.get("outcome")
    if isinstance(name, str) and name:
        return name
    if ev.get("returned"):
        return "return"
    if ev.get("hit") and not ev.get("reason"):
        return "hit"
    return str(ev.get("reason") or "miss")


def _short(text: str, n: int = MAX_LABEL_CHARS) -> str:
    return text if len(text) <= n else text[: n - 3] + "..."


def outcome_label(ev: dict[str, Any], no_plan_reason: str | None = None) -> str:
    """One-line label: the outcome in words, with the planner's last refusal for a ball it never planned.

    no_plan_reason: the last NoPlan reason the pipeline gave during this ball (None: none seen).
    """
    name = outcome_name(ev)
    word = OUTCOME_WORDS.get(name, name.replace("_", " "))
    if name in ("no_valid_plan", "late") and no_plan_reason:
        return _short(f"{word}: {no_plan_reason}")
    if ev.get("timed_out") and name not in ("return",):
        return _short(f"{word} (trial cut off)")
    return word


def _xyz(value: Any) -> np.ndarray | None:
    if value is None:
        return None
    a = np.asarray(value, dtype=float).reshape(-1)
    if a.size == 2:
        a = np.array([a[0], a[1], 0.0])
    return a[:3] if a.size >= 3 and np.all(np.isfinite(a[:3])) else None


@dataclass(frozen=True)
class BallOutcome:
    """One finished ball as the console shows it: index (1-based, this console's count), outcome, label, why, anchor [m]."""

    number: int
    outcome: str
    label: str
    why: str
    p_world_anchor: np.ndarray
    t_s: float


class BallMemory:
    """What the scene saw of the current ball: planned contact, last estimate, the true ball over time (sim)."""

    def __init__(self) -> None:
        self.p_world_planned_hit: np.ndarray | None = None
        self.p_world_estimate: np.ndarray | None = None
        self.no_plan_reason: str | None = None
        self.truth: deque[tuple[float, np.ndarray]] = deque(maxlen=600)  # (t [s], p_world (3,) [m])

    def observe(self, snap: Any) -> None:
        plan = getattr(snap.plans, "current", None)
        if plan is not None and getattr(plan, "valid", False):
            p = _xyz(getattr(plan, "p_world_hit", None))
            if p is not None:
                self.p_world_planned_hit = p
            self.no_plan_reason = None
        elif plan is not None and getattr(plan, "reasons", None):
            self.no_plan_reason = str(plan.reasons[0])
        ball = snap.ball
        if ball is not None:
            p = _xyz(ball.p_world)
            if p is not None:
                self.p_world_estimate = p
            t = _xyz(ball.truth_world)
            if t is not None and t[2] > -1.0:
                self.truth.append((float(snap.t_s), t))

    def truth_at(self, t_s: float) -> np.ndarray | None:
        """The true ball nearest t_s (within 0.1 s), or None."""
        best = min(self.truth, key=lambda e: abs(e[0] - t_s), default=None)
        return None if best is None or abs(best[0] - t_s) > 0.1 else best[1]

    def anchor(self, ev: dict[str, Any], fallback: np.ndarray) -> np.ndarray:
        """Where the ball ended: landing point after a hit, else the contact, else the planned contact or the estimate."""
        landing = _xyz(ev.get("p_landing_world"))
        if landing is not None:
            return landing
        t_hit = ev.get("t_hit_s")
        if isinstance(t_hit, (int, float)) and math.isfinite(t_hit):
            p = self.truth_at(float(t_hit))
            if p is not None:
                return p
        for p in (self.p_world_planned_hit, self.p_world_estimate):
            if p is not None:
                return p
        return fallback


class OutcomeTracker:
    """Turns the snapshots' outcome events into BallOutcomes; remembers which measured points are history."""

    def __init__(self, recent: int = RECENT_BALLS) -> None:
        self.recent: deque[BallOutcome] = deque(maxlen=recent)
        self.memory = BallMemory()
        self.latest: BallOutcome | None = None
        self.label_visible = False
        self._trials_seen: int | None = None
        self._stale: set[bytes] = set()

    @staticmethod
    def _rows(points: Any) -> np.ndarray:
        return np.asarray(points if points is not None else np.zeros((0, 3)), dtype=float).reshape(-1, 3)

    def fresh(self, points: Any) -> np.ndarray:
        """The rows of (N, 3) points that do not belong to a ball whose outcome is already known."""
        rows = self._rows(points)
        if not self._stale or len(rows) == 0:
            return rows
        keep = [i for i, r in enumerate(rows) if r.tobytes() not in self._stale]
        return rows[keep]

    def update(self, snap: Any) -> BallOutcome | None:
        """Follow one snapshot; returns the BallOutcome of a ball that has just ended, else None."""
        trials = int(snap.stats.trials)
        ev = snap.stats.last_outcome
        if self._trials_seen is None:  # a console opened mid-session shows only balls from now on
            self._trials_seen = trials
        self.memory.observe(snap)
        ended = None
        if trials > self._trials_seen and ev is not None:
            ended = self._ended(snap, dict(ev))
        self._trials_seen = trials
        if self.label_visible and ended is None and snap.ball is not None:
            # the next ball is in flight once measurements that are not history arrive: the old label goes
            if len(self.fresh(snap.ball.measured_world)) or len(self.fresh(snap.ball.rejected_world)):
                self.label_visible = False
        return ended

    def _ended(self, snap: Any, ev: dict[str, Any]) -> BallOutcome:
        robot = getattr(snap, "robot", None)
        fallback = np.array([0.0, 0.0, 1.0])
        if robot is not None and _xyz(robot.T_world_pelvis[:3, 3]) is not None:
            fallback = np.asarray(robot.T_world_pelvis[:3, 3], dtype=float) + [0.5, 0.0, 0.5]
        name = outcome_name(ev)
        why = OUTCOME_MEANING.get(name, name)
        if name in ("no_valid_plan", "late") and self.memory.no_plan_reason:
            why = f"{why}; planner: {self.memory.no_plan_reason}"
        number = (self.latest.number + 1) if self.latest is not None else 1
        t_s = ev.get("t_s")
        out = BallOutcome(number=number, outcome=name, label=outcome_label(ev, self.memory.no_plan_reason), why=why,
                          p_world_anchor=self.memory.anchor(ev, fallback),
                          t_s=float(t_s) if isinstance(t_s, (int, float)) else float(snap.t_s))  # fmt: skip
        self.latest = out
        self.recent.appendleft(out)
        self.label_visible = True
        if snap.ball is not None:
            self._stale = {r.tobytes() for r in self._rows(snap.ball.measured_world)}
            self._stale |= {r.tobytes() for r in self._rows(snap.ball.rejected_world)}
        self.memory = BallMemory()
        return out


def recent_balls_markdown(recent: list[BallOutcome] | deque) -> str:
    """The recent-balls list: newest first, the outcome word coloured, and why."""
    if not recent:
        return "No balls yet: launch one."
    lines = ["| ball | outcome | why |", "|---|---|---|"]
    for b in recent:
        colour = OUTCOME_COLOURS.get(b.outcome, (60, 200, 90) if b.outcome == "return" else MISS_COLOUR)
        word = OUTCOME_WORDS.get(b.outcome, b.outcome)
        lines.append(f"| {b.number} | <span style='color:rgb{colour}'>**{word}**</span> | {b.why} |")
    return "\n".join(lines)


class RecentBallsPanel:
    """The last few balls with their outcome and why (newest first), from the scene's OutcomeTracker."""

    def __init__(self, gui, tracker: OutcomeTracker) -> None:
        self._tracker = tracker
        self._shown: int | None = None
        with gui.add_folder("Recent balls"):
            self.table = gui.add_markdown(recent_balls_markdown([]))

    def update(self, snap: Any) -> None:
        latest = self._tracker.latest
        number = None if latest is None else latest.number
        if number != self._shown:
            self._shown = number
            self.table.content = recent_balls_markdown(self._tracker.recent)
