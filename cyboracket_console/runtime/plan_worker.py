"""Re-planning off the command loop: PipelineCore.plan on a private fork of the core in a worker thread.

Who owns what while a plan is in flight (real time only; lockstep plans synchronously):
- the scheduler thread owns the core: the filter (perception updates it), the swing machine and
  the base-velocity estimator (the command loop steps them), ``last_plan`` and the planner it
  reads, and the config;
- the worker owns a fork made on the scheduler thread at the plan's due time: copies of the
  filter, the planner and the swing machine, sharing only immutable things (the reach region,
  the frozen configs, the base velocity estimated at that time), so nothing the worker writes is
  visible to the command loop and nothing the scheduler writes changes the plan being made;
- the handover is on the scheduler thread, between ticks: the fork's planner and its PlanCycle
  replace the core's by reference together (``adopt``), so a command tick sees the old plan or
  the whole new one, never a half-updated one. A result made before a reset, a config change or
  a state change (``invalidate``) is dropped: it planned for a ball, a config or a swing that no
  longer is.
"""
from __future__ import annotations

import copy
import logging
import threading
import time
from collections import deque
from dataclasses import dataclass
from enum import Enum

import numpy as np

from pipeline.core import PipelineCore, PlanCycle
from pipeline.planning.base_motion import BasePose

log = logging.getLogger(__name__)


def _is_immutable(value: object) -> bool:
    """Values a stage replaces rather than changes: scalars, enums, tuples and frozen dataclasses (configs, plans)."""
    if value is None or isinstance(value, (bool, int, float, str, Enum, tuple)):
        return True
    params = getattr(type(value), "__dataclass_params__", None)
    return params is not None and params.frozen


def _state_copy(stage: object, shared: tuple[object, ...]) -> object:
    """A copy of a stage object whose state the original's later steps cannot change.

    Immutable attributes and those in ``shared`` are shared, arrays and containers are copied (a
    step may change them in place), anything else is deep-copied."""
    out = copy.copy(stage)
    for name, value in vars(stage).items():
        if _is_immutable(value) or any(value is s for s in shared):
            continue
        if isinstance(value, np.ndarray):
            setattr(out, name, value.copy())
        elif isinstance(value, (list, dict, set, deque)):
            setattr(out, name, copy.copy(value))
        else:
            setattr(out, name, copy.deepcopy(value))
    return out


def fork_for_planning(core: PipelineCore, t_s: float, T_world_pelvis: np.ndarray) -> PipelineCore:
    """A copy of ``core`` that ``plan(t_s, ...)`` may run on in another thread (call on the core's owner thread).

    The base velocity at t_s is estimated here, on the core (as a synchronous plan at t_s would):
    the fork's ``base_velocity(t_s, ...)`` then returns that estimate without touching the shared
    estimator. Filter, planner and swing machine are state copies; the reach region is shared.
    """
    core.base_velocity(t_s, BasePose.from_transform(T_world_pelvis))
    fork = copy.copy(core)
    shared = (core.reach,)
    fork.filter = _state_copy(core.filter, shared)
    fork.planner = _state_copy(core.planner, shared)
    fork.swing = _state_copy(core.swing, shared)
    return fork


def adopt(core: PipelineCore, fork: PipelineCore, cycle: PlanCycle) -> None:
    """Hand a finished plan over to the core (on the core's owner thread): planner and cycle together."""
    core.planner = fork.planner
    core.plan_invalidated_reason = fork.plan_invalidated_reason
    core.last_plan = cycle


@dataclass(frozen=True)
class PlanResult:
    """A finished plan: the fork it was made on and its cycle (or the error it raised).

    wall_start_s: perf_counter [s] when the worker began; compute_s: how long plan() took [s]."""

    generation: int
    fork: PipelineCore
    cycle: PlanCycle | None
    error: BaseException | None
    wall_start_s: float
    compute_s: float


class PlanWorker:
    """One thread that runs one plan at a time; the scheduler submits and takes results between ticks."""

    def __init__(self, name: str = "cyboracket-planner") -> None:
        self._name = name
        self._cv = threading.Condition()
        self._job: tuple | None = None
        self._result: PlanResult | None = None
        self._running = False  # a job is queued or being planned
        self._generation = 0
        self._closed = False
        self._thread: threading.Thread | None = None

    @property
    def busy(self) -> bool:
        """A plan is queued, running, or finished and not yet taken (a new fork would miss its planner update)."""
        with self._cv:
            return self._running or self._result is not None

    def submit(self, core: PipelineCore, t_s: float, T_world_pelvis: np.ndarray, invalid_reason: str | None) -> bool:
        """Start planning at t_s on a fork of ``core``; False (nothing started) while ``busy``.

        A finished plan must be taken (and adopted) before the next fork is made: the next plan
        starts from the planner state that plan left (its current and fallback plans)."""
        with self._cv:
            if self._running or self._result is not None or self._closed:
                return False
            generation = self._generation
        fork = fork_for_planning(core, t_s, T_world_pelvis)
        T = np.array(T_world_pelvis, dtype=float, copy=True)
        with self._cv:
            self._job = (generation, fork, float(t_s), T, invalid_reason)
            self._running = True
            if self._thread is None or not self._thread.is_alive():
                self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
                self._thread.start()
            self._cv.notify_all()
        return True

    def take(self) -> PlanResult | None:
        """The finished plan not yet taken, if it is of the current generation (else None)."""
        with self._cv:
            result, self._result = self._result, None
            return result if result is not None and result.generation == self._generation else None

    def invalidate(self) -> None:
        """Drop the plan in flight and any untaken result (a reset, a config or a state change)."""
        with self._cv:
            self._generation += 1
            self._result = None

    def wait_idle(self, timeout_s: float) -> bool:
        """Wait until no plan is in flight; False if one still is after timeout_s."""
        with self._cv:
            return self._cv.wait_for(lambda: not self._running, timeout_s)

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the thread (a plan in flight finishes first, its result dropped)."""
        with self._cv:
            self._closed = True
            self._generation += 1
            self._cv.notify_all()
            thread = self._thread
        if thread is not None:
            thread.join(timeout_s)
            if thread.is_alive():
                log.error("planner thread did not stop within %.1f s", timeout_s)

    def _run(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._job is not None or self._closed)
                if self._job is None:
                    return
                generation, fork, t_s, T, reason = self._job
                self._job = None
            wall0 = time.perf_counter()
            cycle = error = None
            try:
                cycle = fork.plan(t_s, T, invalid_reason=reason)
            except Exception as exc:  # noqa: BLE001  (handed to the scheduler, which faults the session)
                error = exc
            result = PlanResult(generation, fork, cycle, error, wall0, time.perf_counter() - wall0)
            with self._cv:
                if generation == self._generation:
                    self._result = result
                self._running = False
                self._cv.notify_all()
                if self._closed:
                    return
