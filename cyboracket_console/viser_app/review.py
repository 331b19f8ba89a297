"""Swing-phase review of a recorded session: timeline with phase bands, play/pause/speed, swing table, the scene.

The pure part (phase bands, swings joined with trial outcomes, the timeline strip image,
next/previous swing) works on the reader's records (`cyboracket_console.runtime.recording`)
and is tested without a server. `ReviewPanel` puts it in the GUI; its callbacks only queue
review actions, which the console's scene thread applies in `tick()`.

Review is an explicit mode: loading a session enters it, and while it lasts a banner at the
top of the panel says that the scene drawn is the recording (with the live state beside it)
and offers *Back to live*. At the cursor the whole scene is the recorded one: the posture here,
the ball, estimate, prediction and plan through ``review_scene.RecordedScene``. The scene is shared by every client (mjviser draws one robot), so
the mode is the console's, not one tab's. Review never outlives a live event the operator must
see: an E-STOP, or the live robot starting a swing, ends it and the live robot is drawn again
at once (`live_exit_reason`).
"""
from __future__ import annotations

import bisect
import logging
import queue
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

PHASE_COLOURS: dict[str, tuple[int, int, int]] = {
    "READY": (70, 80, 90),
    "APPROACH": (60, 140, 220),
    "COCK": (250, 190, 40),
    "CONTACT": (235, 60, 50),
    "FOLLOW_THROUGH": (240, 130, 40),
    "RECOVER": (120, 190, 110),
    "STOPPED": (150, 40, 160),
}
SWING_START_PHASE = "COCK"
LIVE_SWING_PHASES = frozenset({"COCK", "CONTACT", "FOLLOW_THROUGH"})  # the live robot swings: review must end
PLAYBACK_SPEEDS = ("0.1x", "0.25x", "0.5x", "1x", "2x")


@dataclass(frozen=True)
class PhaseBand:
    """The robot was in `phase` from t_start_s to t_end_s [s]."""

    t_start_s: float
    t_end_s: float
    phase: str


@dataclass(frozen=True)
class SwingRow:
    """One swing: COCK starts it at t_start_s, contact phase begins at t_contact_s (nan if never), ends at t_end_s [s].

    outcome: the trial outcome decided during or right after it ("return", "hit", or the miss reason), or "-".
    """

    index: int
    t_start_s: float
    t_contact_s: float
    t_end_s: float
    outcome: str
    miss_reason: str | None


def phase_bands(events: list[Any], t_range_s: tuple[float, float], initial_phase: str = "READY") -> list[PhaseBand]:
    """Contiguous phase bands over t_range_s from transition events (each with t_s, to_phase), in time order."""
    t0, t1 = t_range_s
    bands: list[PhaseBand] = []
    phase, since = initial_phase, t0
    for ev in sorted(events, key=lambda e: e.t_s):
        if ev.t_s < t0 or ev.t_s > t1:
            if ev.t_s < t0:
                phase = str(ev.to_phase)
            continue
        if ev.t_s > since:
            bands.append(PhaseBand(since, ev.t_s, phase))
        phase, since = str(ev.to_phase), ev.t_s
    if t1 > since:
        bands.append(PhaseBand(since, t1, phase))
    return bands


def phase_at(bands: list[PhaseBand], t_s: float) -> str:
    starts = [b.t_start_s for b in bands]
    i = max(bisect.bisect_right(starts, t_s) - 1, 0)
    return bands[i].phase if bands else "READY"


def swing_rows(bands: list[PhaseBand], trials: list[Any]) -> list[SwingRow]:
    """Swings (a COCK band and the swinging bands after it) joined with the first trial decided after each starts."""
    rows: list[SwingRow] = []
    i = 0
    while i < len(bands):
        if bands[i].phase != SWING_START_PHASE:
            i += 1
            continue
        start, contact, end = bands[i].t_start_s, float("nan"), bands[i].t_end_s
        j = i + 1
        while j < len(bands) and bands[j].phase in ("CONTACT", "FOLLOW_THROUGH", "RECOVER"):
            if bands[j].phase == "CONTACT" and np.isnan(contact):
                contact = bands[j].t_start_s
            end = bands[j].t_end_s
            j += 1
        rows.append(SwingRow(len(rows), start, contact, end, "-", None))
        i = j
    trials = sorted(trials, key=lambda t: t.t_s)
    used: set[int] = set()
    for k, row in enumerate(rows):
        next_start = rows[k + 1].t_start_s if k + 1 < len(rows) else float("inf")
        for n, trial in enumerate(trials):
            if n not in used and row.t_start_s <= trial.t_s < next_start:
                used.add(n)
                rows[k] = SwingRow(row.index, row.t_start_s, row.t_contact_s, row.t_end_s, str(trial.outcome),
                                   trial.miss_reason)  # fmt: skip
                break
    return rows


def adjacent_swing(rows: list[SwingRow], t_s: float, direction: int) -> float | None:
    """Start time of the next (direction +1) or previous (-1) swing from t_s, None when there is none."""
    starts = [r.t_start_s for r in rows]
    if direction > 0:
        later = [s for s in starts if s > t_s + 1e-6]
        return min(later) if later else None
    earlier = [s for s in starts if s < t_s - 1e-6]
    return max(earlier) if earlier else None


def timeline_strip(bands: list[PhaseBand], t_range_s: tuple[float, float], cursor_t_s: float | None,
                   width: int = 480, height: int = 28) -> np.ndarray:  # fmt: skip
    """RGB strip (height, width, 3) uint8: one colour per phase band, a white cursor line at cursor_t_s."""
    t0, t1 = t_range_s
    img = np.zeros((height, width, 3), dtype=np.uint8)
    span = max(t1 - t0, 1e-9)
    for b in bands:
        a = int(np.floor((b.t_start_s - t0) / span * width))
        z = int(np.ceil((b.t_end_s - t0) / span * width))
        img[:, max(a, 0) : min(max(z, a + 1), width)] = PHASE_COLOURS.get(b.phase, (128, 128, 128))
    if cursor_t_s is not None:
        x = int(round((cursor_t_s - t0) / span * (width - 1)))
        img[:, max(x - 1, 0) : min(x + 2, width)] = 255
    return img


def swing_table_markdown(rows: list[SwingRow], t0_s: float) -> str:
    if not rows:
        return "No swings in this session."
    lines = ["| # | start [s] | contact [s] | outcome | miss reason |", "|---|---|---|---|---|"]
    for r in rows:
        contact = "-" if np.isnan(r.t_contact_s) else f"{r.t_contact_s - t0_s:.2f}"
        lines.append(f"| {r.index + 1} | {r.t_start_s - t0_s:.2f} | {contact} | {r.outcome} | {r.miss_reason or '-'} |")
    return "\n".join(lines)


def legend_markdown() -> str:
    return " ".join(f"<span style='color:rgb{c}'>&#9632;</span> {p.lower()}" for p, c in PHASE_COLOURS.items())


def live_exit_reason(before: tuple[str, str] | None, now: tuple[str, str]) -> str | None:
    """Why review must end when the live (session state, swing phase) goes from `before` to `now`, or None.

    An E-STOP, and a swing of the live robot in a running session, are what an operator must
    watch as they happen (on a real G1 the recorded pose would hide a motion that is happening).
    Only the event ends review: a session that is already latched in E-STOP can still be reviewed.
    before: the live pair at the previous tick (None: the first tick of this review).
    """
    state, phase = now
    was_state, was_phase = before if before is not None else ("", "")
    if state == "ESTOPPED" and was_state != "ESTOPPED" and before is not None:
        return "E-STOP"
    swinging = state == "RUNNING" and phase in LIVE_SWING_PHASES
    was_swinging = was_state == "RUNNING" and was_phase in LIVE_SWING_PHASES
    if swinging and (not was_swinging or before is None):  # a swing began, or a session resumed mid-swing
        return f"the live robot started a swing ({phase})"
    return None


class SessionReview:
    """A loaded recording prepared for review: time range, bands, swings, posture lookup."""

    def __init__(self, recording) -> None:
        self.recording = recording
        rng = recording.time_range_s
        self.t_range_s = rng if rng is not None else (0.0, 0.0)
        self.bands = phase_bands(recording.swing_events(), self.t_range_s)
        self.swings = swing_rows(self.bands, recording.trials())
        from cyboracket_console.viser_app.review_scene import RecordedScene

        self.scene = RecordedScene(recording)  # the overlays at the cursor, as recorded
        ekf = recording.channels.get("/ekf/state", [])
        self._ekf_t = [m.t_s for m in ekf]
        self._ekf = ekf

    @classmethod
    def load(cls, path: str | Path) -> SessionReview:
        from cyboracket_console.runtime.recording import load_session

        return cls(load_session(path))

    def posture_at(self, t_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(q_joints (29,) [rad], T_world_pelvis (4, 4)) of the robot state nearest t_s, or None."""
        m = self.recording.robot_state_at(t_s)
        if m is None or m.data.get("q_joints") is None or m.data.get("T_world_pelvis") is None:
            return None
        q = np.array([np.nan if v is None else v for v in m.data["q_joints"]], dtype=float)
        T = np.asarray(m.data["T_world_pelvis"], dtype=float).reshape(4, 4)
        return np.nan_to_num(q), T

    def ball_at(self, t_s: float) -> np.ndarray | None:
        """EKF position (3,) [m] nearest t_s (within 0.1 s), or None."""
        if not self._ekf:
            return None
        i = min(max(bisect.bisect_left(self._ekf_t, t_s), 0), len(self._ekf) - 1)
        m = self._ekf[i]
        x = m.data.get("x")
        if x is None or abs(m.t_s - t_s) > 0.1:
            return None
        p = np.array([np.nan if v is None else v for v in x[:3]], dtype=float)
        return p if np.all(np.isfinite(p)) else None


class ReviewPanel:
    """GUI for review mode. Callbacks queue actions; `tick(dt_wall_s)` (scene thread) applies them and plays."""

    def __init__(self, gui, sessions_dir: Path, robot_layer=None) -> None:
        self.sessions_dir = Path(sessions_dir)
        self.robot_layer = robot_layer
        self.review: SessionReview | None = None
        self.t_s = 0.0
        self.playing = False
        self.speed = 1.0
        self._actions: queue.Queue = queue.Queue()
        self._live: tuple[str, str] | None = None  # live (state, phase) at the last tick in review
        self.live_restored = False  # set by tick() when review ended: the caller redraws the live robot
        self.scene_dirty = False  # set when the cursor moved: the caller redraws the recorded scene
        self._plot: tuple[np.ndarray, tuple[float, float]] | None = None
        self.last_exit_reason: str | None = None
        # The banner and its exit button sit above every folder (order < 0), shown only in review.
        self.banner = gui.add_markdown("", order=-2.0, visible=False)
        self.back_to_live = gui.add_button("Back to live", color="yellow", icon="arrow-back-up", order=-1.0,
                                           visible=False, hint="leave review: the scene shows the live robot again")  # fmt: skip
        with gui.add_folder("Review", expand_by_default=False):
            self.session = gui.add_dropdown("Session", self.session_names() or ("(none)",))
            self.refresh = gui.add_button("Refresh list", icon="refresh")
            self.load_button = gui.add_button("Load session", icon="folder-open")
            self.strip = gui.add_image(timeline_strip([], (0.0, 1.0), None), label="Swing phases")
            self.legend = gui.add_markdown(legend_markdown())
            self.plot = gui.add_image(np.zeros((8, 480, 3), dtype=np.uint8), label="Over time")
            self.slider = gui.add_slider("Time [s]", min=0.0, max=1.0, step=0.01, initial_value=0.0, disabled=True)
            self.play = gui.add_button("Play", icon="player-play", disabled=True)
            self.speed_dd = gui.add_dropdown("Speed", PLAYBACK_SPEEDS, initial_value="1x")
            self.prev = gui.add_button("Previous swing", icon="player-skip-back", disabled=True)
            self.next = gui.add_button("Next swing", icon="player-skip-forward", disabled=True)
            self.info = gui.add_markdown("Load a recorded session (MCAP) to review its swings.")
            self.table = gui.add_markdown("")
        self.exit_button = gui.add_button("Exit review", icon="arrow-back-up", disabled=True)
        self.back_to_live.on_click(lambda _: self._actions.put(("exit", "operator")))
        self.exit_button.on_click(lambda _: self._actions.put(("exit", "operator")))
        self.refresh.on_click(lambda _: self._actions.put(("refresh",)))
        self.load_button.on_click(lambda _: self._actions.put(("load", self.session.value)))
        self.slider.on_update(lambda e: e.client is not None and self._actions.put(("seek", float(self.slider.value))))
        self.play.on_click(lambda _: self._actions.put(("toggle",)))
        self.speed_dd.on_update(lambda _: self._actions.put(("speed", self.speed_dd.value)))
        self.prev.on_click(lambda _: self._actions.put(("jump", -1)))
        self.next.on_click(lambda _: self._actions.put(("jump", +1)))

    @property
    def active(self) -> bool:
        return self.review is not None

    def recorded_snapshot(self, live: Any) -> Any:
        """The scene at the cursor as recorded (a Snapshot for ConsoleScene.update); `live` only fills the rest."""
        return self.review.scene.snapshot_at(self.t_s, live)

    def session_names(self) -> tuple[str, ...]:
        if not self.sessions_dir.is_dir():
            return ()
        return tuple(sorted((p.name for p in self.sessions_dir.glob("*.mcap")), reverse=True))

    def open(self, review: SessionReview) -> None:
        """Show a prepared review (also used directly by tests and `cyboracket console --review`)."""
        self.review = review
        self.live_restored, self._live = False, None
        t0, t1 = review.t_range_s
        self.slider.min, self.slider.max = 0.0, max(t1 - t0, 0.01)
        self.slider.disabled = self.play.disabled = self.prev.disabled = self.next.disabled = False
        self.exit_button.disabled = False
        self.back_to_live.visible = self.banner.visible = True
        log.info("review mode: %s (the scene shows the recorded robot)", Path(review.recording.path).name)
        self.t_s = t0
        from cyboracket_console.viser_app.review_scene import review_plot

        try:  # the plot is a help, not the review: a session it cannot draw is still reviewed
            self._plot = review_plot(review.scene, review.t_range_s)
        except Exception as exc:  # noqa: BLE001
            log.warning("review plot of %s failed: %s", review.recording.path, exc)
            self._plot = None
        self.table.content = swing_table_markdown(review.swings, t0)
        n_hits = sum(r.outcome in ("hit", "return") for r in review.swings)
        trunc = " (file was cut short)" if getattr(review.recording, "truncated", False) else ""
        self.info.content = f"**{Path(review.recording.path).name}**{trunc}: {t1 - t0:.1f} s, {len(review.swings)} swings, {n_hits} hit"
        self._show()

    def exit(self, reason: str) -> None:
        """Leave review: controls off, banner hidden, `live_restored` set so the live robot is redrawn."""
        if self.review is None:
            return
        name = Path(self.review.recording.path).name
        self.review, self.playing = None, False
        self.play.label = "Play"
        self.slider.disabled = self.play.disabled = self.prev.disabled = self.next.disabled = True
        self.exit_button.disabled = True
        self.back_to_live.visible = self.banner.visible = False
        self.live_restored, self.last_exit_reason = True, reason
        self.info.content = f"Review of **{name}** ended ({reason}); the scene shows the live robot."
        log.info("review mode ended (%s): the scene shows the live robot", reason)

    def _apply(self, action: tuple) -> None:
        kind = action[0]
        if kind == "exit":
            self.exit(action[1])
        elif kind == "refresh":
            self.session.options = self.session_names() or ("(none)",)
        elif kind == "load":
            path = self.sessions_dir / action[1]
            try:
                self.open(SessionReview.load(path))
            except Exception as exc:  # a broken file must not take the console down; say why
                log.warning("cannot review %s: %s", path, exc)
                self.info.content = f"**Cannot load {action[1]}:** {exc}"
        elif self.review is None:
            return
        elif kind == "seek":
            self.t_s = self.review.t_range_s[0] + action[1]
        elif kind == "toggle":
            self.playing = not self.playing
            self.play.label = "Pause" if self.playing else "Play"
        elif kind == "speed":
            self.speed = float(str(action[1]).rstrip("x"))
        elif kind == "jump":
            t = adjacent_swing(self.review.swings, self.t_s, action[1])
            if t is not None:
                self.t_s = t

    def tick(self, dt_wall_s: float, snap: Any = None) -> None:
        """Apply queued actions, advance playback, draw the posture at the cursor (scene thread only).

        snap: the live snapshot; an E-STOP or a live swing in it ends review (see live_exit_reason),
        and the banner shows its state beside the recording.
        """
        changed = False
        while True:
            try:
                self._apply(self._actions.get_nowait())
                changed = True
            except queue.Empty:
                break
        if self.review is not None and snap is not None:
            now = (str(getattr(snap.state, "value", snap.state)).upper(), str(snap.swing.phase))
            reason = live_exit_reason(self._live, now)
            if reason is not None:
                self.exit(reason)
            elif now != self._live:
                self._live, changed = now, True
        if self.review is None:
            return
        if self.playing:
            t0, t1 = self.review.t_range_s
            self.t_s = min(self.t_s + dt_wall_s * self.speed, t1)
            if self.t_s >= t1:
                self.playing = False
                self.play.label = "Play"
            changed = True
        if changed:
            self._show()

    def _show(self) -> None:
        review = self.review
        t0, _ = review.t_range_s
        self.slider.value = round(self.t_s - t0, 2)
        self.strip.image = timeline_strip(review.bands, review.t_range_s, self.t_s)
        if self._plot is not None:
            from cyboracket_console.viser_app.review_scene import with_cursor

            self.plot.image = with_cursor(self._plot[0], self._plot[1], review.t_range_s, self.t_s)
        self.scene_dirty = True
        posture = review.posture_at(self.t_s)
        if self.robot_layer is not None and posture is not None:
            self.robot_layer.set_state(posture[0], posture[1], review.ball_at(self.t_s))
        phase = phase_at(review.bands, self.t_s)
        self.legend.content = f"{legend_markdown()}<br>**{phase}** at {self.t_s - t0:.2f} s"
        live = "" if self._live is None else f" Live: {self._live[0].lower()}, phase {self._live[1]}."
        self.banner.content = (f"**REVIEW MODE**: the robot and overlays shown are the recording "
                               f"`{Path(review.recording.path).name}` at {self.t_s - t0:.2f} s ({phase}), "
                               f"not the live robot.{live}")  # fmt: skip
