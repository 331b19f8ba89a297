"""Watchdogs: staleness of the camera, the robot state and the SONIC link, judged on the runtime's clock.

Pure logic: the runtime feeds it times and link status each command cycle and acts on the
verdict. A stale camera only invalidates the plan (graceful degradation); a stale robot state,
a SONIC link that stopped publishing, or a dead link thread is a fault (safe stop).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from pipeline.config import WatchdogConfig


@dataclass(frozen=True)
class WatchdogVerdict:
    """camera_stale: plan must be invalidated (reason in camera_reason); fault: safe-stop reason or None."""

    camera_stale: bool
    camera_reason: str | None
    fault: str | None


class Watchdog:
    """Tracks the last camera frame and judges link health; ``arm(t)`` starts the grace period."""

    def __init__(self, config: WatchdogConfig = WatchdogConfig()) -> None:
        self.config = config
        self._armed_at = math.inf
        self.last_frame_s = -math.inf

    def arm(self, t_s: float) -> None:
        """Start judging (after the grace period) from t_s [s], e.g. at Start."""
        self._armed_at = t_s
        self.last_frame_s = t_s

    def disarm(self) -> None:
        self._armed_at = math.inf

    def frame_arrived(self, t_s: float) -> None:
        self.last_frame_s = max(self.last_frame_s, t_s)

    def check(self, t_s: float, state_age_s: float, publish_age_s: float, link_error: str | None) -> WatchdogVerdict:
        """Verdict at t_s [s] given the robot-state age, the time since the last SONIC publish [s] and a link error."""
        cfg = self.config
        if link_error is not None:
            return WatchdogVerdict(False, None, f"SONIC link error: {link_error}")
        if t_s < self._armed_at + cfg.grace_s:
            return WatchdogVerdict(False, None, None)
        fault = None
        if state_age_s > cfg.state_stale_s:
            fault = f"robot state stale: {_age(state_age_s)} > {cfg.state_stale_s:.2f} s"
        elif publish_age_s > cfg.bridge_stale_s:
            fault = f"SONIC link stale: no planner message published for {_age(publish_age_s)} > {cfg.bridge_stale_s:.2f} s"
        camera_age = t_s - self.last_frame_s
        stale = camera_age > cfg.camera_stale_s
        reason = f"camera stale: no frame for {camera_age:.2f} s > {cfg.camera_stale_s:.2f} s" if stale else None
        return WatchdogVerdict(stale, reason, fault)


def _age(age_s: float) -> str:
    return "never" if not math.isfinite(age_s) else f"{age_s:.2f} s"
