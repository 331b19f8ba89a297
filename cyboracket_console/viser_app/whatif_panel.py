"""The console's *What if* panel: a recorded session's balls with changed parameters, run in a separate process.

The operator picks a recorded session, types the changes in the registry's names
(``hit_height=1.1 reaction_window_max=1.2``), and presses *Run what-if*. The panel starts
``python -m cyboracket_console replay FILE --set ... --json [--resimulate]`` as a child process
at a lower CPU priority (it never runs in the console's or the runtime's threads, so the live
loops keep their rates), follows its per-ball progress, and shows the per-ball comparison when
it ends. Cancel ends the child it started (by its own process id).
"""
from __future__ import annotations

import json
import logging
import os
import queue
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

WHATIF_NICE = 10  # the child's CPU niceness: the live session's loops come first


def _nice() -> None:  # runs in the child before exec
    try:
        os.nice(WHATIF_NICE)
    except OSError:
        pass


def _fmt(x: Any, scale: float = 1.0, spec: str = ".3f") -> str:
    return "-" if x is None else format(float(x) * scale, spec)


def comparison_markdown(report: dict[str, Any]) -> str:
    """The per-ball comparison of a what-if report (whatif.WhatIfReport as JSON) as a markdown table."""
    changes = ", ".join(f"`{k}={v:g}`" for k, v in report.get("changes", {}).items()) or "(no changes)"
    s = report.get("summary", {})
    if report.get("mode") == "resimulate":
        lines = [f"**Resimulated** with {changes}", "", "| ball | recorded | session params | with changes |",
                 "|---|---|---|---|"]  # fmt: skip
        for b in report.get("balls", []):
            base, new = b["baseline"]["outcome"], b["changed"]["outcome"]
            mark = "" if base == new else " &larr; changed"
            lines.append(f"| {b['index']} | {b.get('recorded') or '-'} | {base} | **{new}**{mark} |")
        lines += ["", f"hits {s.get('hits_baseline')} &rarr; {s.get('hits_changed')} ({s.get('hit_difference', 0):+d}), "
                      f"returns {s.get('returns_baseline')} &rarr; {s.get('returns_changed')} "
                      f"({s.get('return_difference', 0):+d}) over {s.get('balls')} paired balls"]  # fmt: skip
    else:
        lines = [f"**Replayed** the measurements with {changes} (open loop: plans, not outcomes)", "",
                 "| ball | recorded | sent t_hit [s] | what-if t_hit [s] | &Delta;t_hit [ms] | &Delta;contact [cm] "
                 "| &Delta;base [cm] | &Delta;commit [ms] |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for b in report.get("balls", []):
            d, sent, new = b["diff"], b["sent"], b["changed"]
            what = _fmt(new.get("t_hit_s")) if new.get("valid") else f"no plan ({d['validity']})"
            lines.append(f"| {b['index']} | {b.get('recorded') or '-'} | {_fmt(sent.get('t_hit_s'))} | {what} | "
                         f"{_fmt(d['dt_hit_s'], 1e3, '+.0f')} | {_fmt(d['dp_hit_m'], 1e2, '.1f')} | "
                         f"{_fmt(d['dbase_m'], 1e2, '.1f')} | {_fmt(d['dt_commit_s'], 1e3, '+.0f')} |")  # fmt: skip
        lines += ["", f"plans: {s.get('plans_sent')} sent &rarr; {s.get('plans_changed')} with the changes"]
    lines += [f"<br>*{n}*" for n in report.get("notes", [])]
    return "\n".join(lines)


class WhatIfPanel:
    """GUI of the counterfactual replay. Callbacks queue actions; `update(snapshot)` (scene thread) applies them."""

    def __init__(self, gui, sessions_dir: Path, registry) -> None:
        self.sessions_dir = Path(sessions_dir)
        self._registry = registry
        self._actions: queue.Queue = queue.Queue()
        self.process: subprocess.Popen | None = None
        self._out = self._err = None
        self.last_report: dict[str, Any] | None = None
        names = ", ".join(f"{s.name} ({s.label}{f' [{s.unit}]' if s.unit else ''})" for s in registry.specs[:6])
        with gui.add_folder("What if", expand_by_default=False):
            self.session = gui.add_dropdown("Session", self.session_names() or ("(none)",))
            self.refresh = gui.add_button("Refresh sessions", icon="refresh")
            self.changes = gui.add_text("Changes", "hit_height=1.0",
                                        hint=f"NAME=VALUE ..., the sliders' names: {names}, ...")  # fmt: skip
            self.resimulate = gui.add_checkbox("Resimulate", False,
                                               hint="simulated sessions: fly the launches again and compare outcomes")  # fmt: skip
            self.run_button = gui.add_button("Run what-if", icon="flask")
            self.cancel = gui.add_button("Cancel", icon="x", disabled=True)
            self.status = gui.add_markdown("Replays a recorded session with changed parameters (separate process).")
            self.table = gui.add_markdown("")
        self.refresh.on_click(lambda _: self._actions.put(("refresh",)))
        self.run_button.on_click(lambda _: self._actions.put(("run", self.session.value, self.changes.value,
                                                              bool(self.resimulate.value))))  # fmt: skip
        self.cancel.on_click(lambda _: self._actions.put(("cancel",)))

    def session_names(self) -> tuple[str, ...]:
        if not self.sessions_dir.is_dir():
            return ()
        return tuple(sorted((p.name for p in self.sessions_dir.glob("*.mcap")), reverse=True))

    def command(self, session: str, changes: str, resimulate: bool) -> list[str]:
        """The child's command line; raises ValueError (ParamError, WhatIfError) for bad changes or no session."""
        from cyboracket_console.whatif import WhatIfError, parse_settings

        path = self.sessions_dir / session
        if not path.is_file():
            raise WhatIfError(f"no recorded session {session!r} in {self.sessions_dir}")
        values = parse_settings([changes], self._registry)
        argv = [sys.executable, "-m", "cyboracket_console", "replay", str(path), "--json"]
        for name, value in values.items():
            argv += ["--set", f"{name}={value}"]
        return argv + (["--resimulate"] if resimulate else [])

    def start(self, session: str, changes: str, resimulate: bool) -> None:
        if self.process is not None:
            self.status.content = "A what-if run is in progress: wait for it or cancel it."
            return
        try:
            argv = self.command(session, changes, resimulate)
        except ValueError as exc:
            self.status.content = f"**Refused:** {exc}"
            return
        # O_APPEND: the child shares these files' offsets with us, so its writes must not land where we seek to read
        self._out, self._err = tempfile.TemporaryFile("a+"), tempfile.TemporaryFile("a+")
        self.process = subprocess.Popen(argv, stdout=self._out, stderr=self._err, stdin=subprocess.DEVNULL,
                                        preexec_fn=_nice if os.name == "posix" else None)  # fmt: skip
        log.info("what-if started (pid %d): %s", self.process.pid, " ".join(argv[3:]))
        self.run_button.disabled, self.cancel.disabled = True, False
        self.status.content = f"Running what-if on **{session}** ({'resimulate' if resimulate else 'replay'})..."
        self.table.content = ""

    def _finish(self, cancelled: bool = False) -> None:
        proc, self.process = self.process, None
        self.run_button.disabled, self.cancel.disabled = False, True
        self._out.seek(0)
        self._err.seek(0)
        out, err = self._out.read(), self._err.read()
        self._out.close()
        self._err.close()
        if cancelled:
            self.status.content = "What-if cancelled."
            return
        lines = [ln for ln in out.strip().splitlines() if ln.strip()]
        if proc.returncode != 0 or not lines:
            why = (lines[-1] if lines else "") or (err.strip().splitlines() or ["no output"])[-1]
            self.status.content = f"**What-if failed** (exit {proc.returncode}): {why}"
            return
        try:
            self.last_report = json.loads(lines[-1])
        except json.JSONDecodeError:
            self.status.content = f"**What-if failed:** unreadable output {lines[-1][:120]!r}"
            return
        self.status.content = f"What-if done: {len(self.last_report.get('balls', []))} ball(s)."
        self.table.content = comparison_markdown(self.last_report)

    def _apply(self, action: tuple) -> None:
        if action[0] == "refresh":
            self.session.options = self.session_names() or ("(none)",)
        elif action[0] == "run":
            self.start(*action[1:])
        elif action[0] == "cancel" and self.process is not None:
            self.process.kill()  # our own child, by its handle
            self.process.wait(timeout=5.0)
            self._finish(cancelled=True)

    def update(self, snap: Any = None) -> None:
        while True:
            try:
                self._apply(self._actions.get_nowait())
            except queue.Empty:
                break
        if self.process is None:
            return
        if self.process.poll() is None:
            self._err.seek(0)
            progress = [ln for ln in self._err.read().splitlines() if ln.startswith("ball ")]
            if progress:
                self.status.content = f"Running what-if... {progress[-1]}"
            return
        self._finish()

    def close(self) -> None:
        """End a run still in progress (the console is stopping)."""
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait(timeout=5.0)
