"""Fault injection: hooks the runtime calls at its boundaries so tests and the console can break things on purpose.

Each fault is switched on with ``FaultInjector.set(name, **options)`` and off with ``clear``;
the runtime passes camera samples through ``camera``, asks ``link_down`` before publishing and
before reading robot state, and calls ``raise_in(loop)`` at the top of every loop body.
Faults act only on what crosses a boundary, never on pipeline internals.
"""
from __future__ import annotations

import dataclasses
import logging
import threading
import time
from typing import Any

import numpy as np

from cyboracket_console.runtime.backends import CameraSample

log = logging.getLogger(__name__)

FAULTS = ("camera_drop", "nan_depth", "zero_depth", "false_detections", "sonic_link_lost", "loop_exception", "slow_loop")


class FaultError(ValueError):
    """An unknown fault name or option."""


class InjectedFault(RuntimeError):
    """The exception ``loop_exception`` raises inside a loop."""


class FaultInjector:
    """Thread-safe switchboard of faults; deterministic given its seed."""

    def __init__(self, seed: int = 0) -> None:
        self._lock = threading.Lock()
        self._active: dict[str, dict[str, Any]] = {}
        self._rng = np.random.default_rng(seed)
        self.counts: dict[str, int] = {name: 0 for name in FAULTS}

    def set(self, name: str, **options: Any) -> None:
        """Switch a fault on. Options: false_detections(count=N, spread_m=S); loop_exception(loop="planning", once=True);
        slow_loop(loop="command", delay_s=0.05): every run of that loop takes delay_s [s] longer (an overloaded machine)."""
        if name not in FAULTS:
            raise FaultError(f"unknown fault {name!r}; faults: {', '.join(FAULTS)}")
        with self._lock:
            self._active[name] = dict(options)

    def clear(self, name: str | None = None) -> None:
        with self._lock:
            if name is None:
                self._active.clear()
            else:
                self._active.pop(name, None)

    def active(self) -> tuple[str, ...]:
        with self._lock:
            return tuple(self._active)

    def _count(self, name: str) -> None:
        self.counts[name] += 1

    def camera(self, samples: list[CameraSample]) -> list[CameraSample]:
        """Camera samples after drop / corrupted depth / extra false detections."""
        with self._lock:
            active = dict(self._active)
        if not active:
            return samples
        if "camera_drop" in active:
            self.counts["camera_drop"] += len(samples)
            return []
        out = []
        for s in samples:
            if "nan_depth" in active or "zero_depth" in active:
                s = self._corrupt_depth(s, np.nan if "nan_depth" in active else 0.0)
            out.append(s)
            opts = active.get("false_detections")
            if opts is not None:
                out.extend(self._false_detections(s, int(opts.get("count", 3)), float(opts.get("spread_m", 3.0))))
                with self._lock:
                    left = int(opts.get("frames", 10)) - 1
                    if left <= 0:
                        self._active.pop("false_detections", None)
                    else:
                        self._active["false_detections"] = {**opts, "frames": left}
        return out

    def _corrupt_depth(self, s: CameraSample, value: float) -> CameraSample:
        name = "nan_depth" if np.isnan(value) else "zero_depth"
        self._count(name)
        if s.frame is not None and s.frame.depth_m is not None:
            depth = np.full_like(s.frame.depth_m, value)
            return dataclasses.replace(s, frame=dataclasses.replace(s.frame, depth_m=depth))
        if s.measurement is not None:
            # A direct measurement is a back-projected depth: NaN depth gives a NaN point; zero depth
            # cannot be back-projected at all (the point sits on the optical centre): no measurement.
            if np.isnan(value):
                p, R = s.measurement
                return dataclasses.replace(s, measurement=(np.full(3, np.nan), R))
            return dataclasses.replace(s, measurement=None)
        return s

    def _false_detections(self, s: CameraSample, count: int, spread_m: float) -> list[CameraSample]:
        self.counts["false_detections"] += count
        base = s.truth_world if s.truth_world is not None else np.array([5.0, 0.0, 1.0])
        fakes = []
        for _ in range(count):
            p = np.asarray(base, dtype=float) + self._rng.normal(0.0, spread_m, 3)
            p[2] = abs(p[2])
            fakes.append(dataclasses.replace(s, measurement=(p, np.eye(3) * 1e-4), frame=None, truth_world=None))
        return fakes

    def link_down(self) -> bool:
        """SONIC link lost: publishes fail and no robot state arrives."""
        with self._lock:
            down = "sonic_link_lost" in self._active
        if down:
            self._count("sonic_link_lost")
        return down

    def raise_in(self, loop: str) -> None:
        """Raise InjectedFault inside ``loop`` ("perception", "planning", "command") when armed for it; slow it down
        when ``slow_loop`` is armed for it."""
        with self._lock:
            slow = self._active.get("slow_loop")
            delay_s = float(slow.get("delay_s", 0.05)) if slow is not None and slow.get("loop", "command") == loop else 0.0
            opts = self._active.get("loop_exception")
            if opts is not None and opts.get("loop", "planning") != loop:
                opts = None
            if opts is not None and opts.get("once", True):
                self._active.pop("loop_exception", None)
        if delay_s > 0.0:
            self._count("slow_loop")
            time.sleep(delay_s)
        if opts is None:
            return
        self._count("loop_exception")
        raise InjectedFault(f"injected exception in the {loop} loop")
