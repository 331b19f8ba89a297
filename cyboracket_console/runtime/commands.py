"""Commands that the console, the HTTP API and the CLI submit to the runtime's queue.

The runtime's loop thread is the only one that acts on them; submitting never mutates state.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True, kw_only=True)
class Start:
    """Start (or restart) the session on the active backend."""


@dataclass(frozen=True, kw_only=True)
class Stop:
    """Safe stop: zero velocity, ready posture, `stop` sent to SONIC; the session ends."""

    reason: str = "operator"


@dataclass(frozen=True, kw_only=True)
class Pause:
    """Freeze the simulation clock (sim) or hold the robot in place (g1)."""


@dataclass(frozen=True, kw_only=True)
class Resume:
    """Leave pause."""


@dataclass(frozen=True, kw_only=True)
class EStop:
    """Emergency stop, accepted from every state; latched until ClearEStop."""

    reason: str = "operator"


@dataclass(frozen=True, kw_only=True)
class ClearEStop:
    """Release a latched e-stop (the session stays stopped until Start)."""


@dataclass(frozen=True, kw_only=True)
class SetParams:
    """Apply parameter changes: dotted names from the parameter registry -> new values."""

    values: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, kw_only=True)
class ResetParams:
    """Restore every tunable parameter to its default."""


@dataclass(frozen=True, kw_only=True)
class Launch:
    """Launch a simulated ball.

    Either explicit (p_world [m], v_world [m/s]), or by speed [m/s], elevation and azimuth
    [deg] from an origin [m], or `preset` to draw `count` balls from a ball-machine preset.
    """

    p_world: tuple[float, float, float] | None = None
    v_world: tuple[float, float, float] | None = None
    speed_mps: float | None = None
    elevation_deg: float | None = None
    azimuth_deg: float | None = None
    origin_world: tuple[float, float, float] | None = None
    preset: str | None = None
    count: int = 1
    interval_s: float = 2.5


@dataclass(frozen=True, kw_only=True)
class SetTimeMode:
    """Simulation only: real time, or lockstep as fast as possible."""

    realtime: bool = True


Command = Start | Stop | Pause | Resume | EStop | ClearEStop | SetParams | ResetParams | Launch | SetTimeMode
