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
    Spin: `spin` is a preset's spin mode (flat, topspin, slice, mixed; None: the preset's mix); one
    ball's spin is topspin_rps/sidespin_rps [rev/s] (topspin < 0: slice) or omega_world_radps [rad/s].
    court: the court profile the balls bounce on (hard, clay, grass; None: the simulator's default).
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
    spin: str | None = None
    topspin_rps: float | None = None
    sidespin_rps: float | None = None
    omega_world_radps: tuple[float, float, float] | None = None
    court: str | None = None


@dataclass(frozen=True, kw_only=True)
class SetTimeMode:
    """Simulation only: real time, or lockstep as fast as possible."""

    realtime: bool = True


@dataclass(frozen=True, kw_only=True)
class SwitchBackend:
    """Replace the backend: MuJoCo simulation ("sim") or a real G1 through SONIC ("g1").

    The running session is safe-stopped first; the new backend starts IDLE (press Start).
    sonic_host: host of SONIC's deploy; planner_port: port our bridge binds (SONIC's 5556);
    state_port: SONIC's g1_debug port (5557); camera: "realsense" or "zmq" (simulator stream).
    """

    kind: str
    sonic_host: str = "localhost"
    planner_port: int = 5556
    state_port: int = 5557
    camera: str = "realsense"

    def __post_init__(self) -> None:
        if self.kind not in BACKEND_KINDS:
            raise ValueError(f"backend kind must be one of {BACKEND_KINDS}, got {self.kind!r}")
        if self.camera not in CAMERA_KINDS:
            raise ValueError(f"camera must be one of {CAMERA_KINDS}, got {self.camera!r}")
        for name in ("planner_port", "state_port"):
            port = getattr(self, name)
            if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
                raise ValueError(f"{name} must be an integer in [1, 65535], got {port!r}")
        if not isinstance(self.sonic_host, str) or not self.sonic_host.strip() or any(c.isspace() for c in self.sonic_host):
            raise ValueError(f"sonic_host must be a host name or address, got {self.sonic_host!r}")


BACKEND_KINDS = ("sim", "g1")
CAMERA_KINDS = ("realsense", "zmq")

Command = Start | Stop | Pause | Resume | EStop | ClearEStop | SetParams | ResetParams | Launch | SetTimeMode | SwitchBackend


class CommandTicket:
    """The runtime's verdict on one submitted command, resolved by the loop thread that applied it.

    ``wait(timeout_s)`` blocks until then (True) or the timeout (False); afterwards ``ok`` says
    whether it took effect and ``detail`` why not (or what it did).
    """

    def __init__(self, command: Any) -> None:
        import threading

        self.command = command
        self.ok: bool | None = None
        self.detail = ""
        self._done = threading.Event()

    def resolve(self, ok: bool, detail: str = "") -> None:
        self.ok, self.detail = bool(ok), detail
        self._done.set()

    @property
    def done(self) -> bool:
        return self._done.is_set()

    def wait(self, timeout_s: float) -> bool:
        """True once the runtime has applied (or refused) the command, False after timeout_s [s]."""
        return self._done.wait(timeout_s)
