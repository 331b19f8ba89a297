"""A small fake runtime for console and API tests: same methods as the real Runtime, physics-based snapshots.

It owns one loop thread at a fixed rate (like the real loops), drains the command queue in
that thread only, flies launched balls ballistically with a bounce (gravity, e = 0.75), and
publishes immutable Snapshots with measurements, an estimate with a shrinking covariance, a
predicted trajectory, an InterceptPlan at the post-bounce hit-plane crossing and swing phases.
"""
from __future__ import annotations

import dataclasses
import math
import queue
import threading
import time

import numpy as np

from cyboracket_console.params import DEFAULT_REGISTRY
from cyboracket_console.runtime import commands as cmd
from cyboracket_console.runtime.snapshot import (
    BallView, CameraView, LoopMetrics, PlanView, PredictionView, RobotView, SessionState, SessionStats,
    Snapshot, SwingView, TargetsView,
)  # fmt: skip
from pipeline.frames import GRAVITY_MPS2, make_transform, rot_z
from pipeline.planning.intercept import InterceptPlan
from pipeline.planning.swing import SwingPhase

RESTITUTION = 0.75
HIT_PARAM = "hit_height"


def ballistic_state(p0: np.ndarray, v0: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, float | None]:
    """Ball state after t [s] of drag-free flight with one floor bounce (vertical restitution only)."""
    p0, v0 = np.asarray(p0, float), np.asarray(v0, float)
    g = GRAVITY_MPS2
    # First time z reaches the ball radius ~0: solve p0z + v0z t - g t^2 / 2 = 0.
    disc = v0[2] ** 2 + 2 * g * p0[2]
    t_b = (v0[2] + math.sqrt(disc)) / g
    if t <= t_b:
        return p0 + v0 * t + 0.5 * np.array([0, 0, -g]) * t**2, v0 + np.array([0, 0, -g]) * t, t_b
    pb = p0 + v0 * t_b + 0.5 * np.array([0, 0, -g]) * t_b**2
    vb = v0 + np.array([0, 0, -g]) * t_b
    vb = np.array([vb[0], vb[1], -RESTITUTION * vb[2]])
    pb[2] = 0.0
    dt = t - t_b
    return pb + vb * dt + 0.5 * np.array([0, 0, -g]) * dt**2, vb + np.array([0, 0, -g]) * dt, t_b


FAKE_GATE_D2 = 13.93  # the chi-square 3-dof quantile of the default gate confidence 0.997


class FakeRuntime:
    """Implements submit / snapshot / metrics / start / stop / close like cyboracket_console.runtime."""

    def __init__(self, rate_hz: float = 60.0, backend: str = "fake") -> None:
        self.rate_hz = rate_hz
        self.backend = backend
        self.params = dict(DEFAULT_REGISTRY.defaults())
        self.submitted: list = []
        self._queue: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._state = SessionState.IDLE
        self._estopped = False
        self._t_s = 0.0
        self._seq = 0
        self._launches: list[tuple[float, np.ndarray, np.ndarray]] = []
        self._ball: tuple[float, np.ndarray, np.ndarray] | None = None
        self._measured: list[np.ndarray] = []
        self._d2: list[float] = []
        self._d2_t: list[float] = []
        self._stats = SessionStats()
        self._rate_measured = 0.0
        self._ticks: list[float] = []
        self._rng = np.random.default_rng(0)
        self._snapshot = self._build()

    # --- runtime API ---------------------------------------------------------------------
    def submit(self, command) -> None:
        self.submitted.append(command)
        self._queue.put(command)

    def snapshot(self) -> Snapshot:
        return self._snapshot

    def metrics(self) -> LoopMetrics:
        return self._snapshot.metrics

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop, name="fake-runtime", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def close(self) -> None:
        self.stop()

    # --- loop ----------------------------------------------------------------------------
    def _loop(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.perf_counter()
        while not self._stop.is_set():
            self._drain()
            if self._state == SessionState.RUNNING:
                self._t_s += period
                self._step()
            now = time.perf_counter()
            self._ticks = [t for t in self._ticks if now - t < 1.0] + [now]
            if len(self._ticks) > 1:
                self._rate_measured = (len(self._ticks) - 1) / (self._ticks[-1] - self._ticks[0])
            self._snapshot = self._build()
            next_t += period
            time.sleep(max(0.0, next_t - time.perf_counter()))
            if time.perf_counter() - next_t > 0.5:
                next_t = time.perf_counter()

    def _drain(self) -> None:
        while True:
            try:
                c = self._queue.get_nowait()
            except queue.Empty:
                return
            if isinstance(c, cmd.EStop):
                self._estopped, self._state = True, SessionState.ESTOPPED
            elif isinstance(c, cmd.ClearEStop):
                self._estopped, self._state = False, SessionState.STOPPED
            elif isinstance(c, cmd.Start) and not self._estopped:
                self._state = SessionState.RUNNING
            elif isinstance(c, cmd.Stop):
                self._state = SessionState.ESTOPPED if self._estopped else SessionState.STOPPED
            elif isinstance(c, cmd.Pause) and self._state == SessionState.RUNNING:
                self._state = SessionState.PAUSED
            elif isinstance(c, cmd.Resume) and self._state == SessionState.PAUSED:
                self._state = SessionState.RUNNING
            elif isinstance(c, cmd.SetParams):
                self.params.update(DEFAULT_REGISTRY.validate_many(c.values))
            elif isinstance(c, cmd.ResetParams):
                self.params = dict(DEFAULT_REGISTRY.defaults())
            elif isinstance(c, cmd.Launch):
                if self._state == SessionState.IDLE:
                    self._state = SessionState.RUNNING
                for i in range(max(1, c.count)):
                    p0, v0 = self._launch_state(c)
                    self._launches.append((self._t_s + i * c.interval_s, p0, v0))

    def _launch_state(self, c: cmd.Launch) -> tuple[np.ndarray, np.ndarray]:
        if c.p_world is not None and c.v_world is not None:
            return np.array(c.p_world, float), np.array(c.v_world, float)
        origin = np.array(c.origin_world if c.origin_world is not None else (20.0, 0.0, 1.0), float)
        speed = c.speed_mps if c.speed_mps is not None else 14.0
        el = math.radians(c.elevation_deg if c.elevation_deg is not None else 8.0)
        az = math.radians(c.azimuth_deg if c.azimuth_deg is not None else 180.0)
        return origin, speed * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])

    def _step(self) -> None:
        if self._ball is None and self._launches and self._launches[0][0] <= self._t_s:
            self._ball = self._launches.pop(0)
            self._measured, self._d2, self._d2_t = [], [], []
        if self._ball is None:
            return
        t0, p0, v0 = self._ball
        p, _, _ = ballistic_state(p0, v0, self._t_s - t0)
        self._measured.append(p + self._rng.normal(0, 0.01, 3))
        # Every 12th measurement an outlier far beyond the gate (some beyond the plot's range); the rest chi-square.
        outlier = len(self._d2) % 12 == 11
        self._d2.append(float(20.0 + 4.0 * self._rng.chisquare(3)) if outlier else float(self._rng.chisquare(3)))
        self._d2_t.append(self._t_s)
        if p[0] < -2.0 or self._t_s - t0 > 4.0:
            hit = bool(self._rng.random() < 0.7)
            misses = dict(self._stats.misses)
            if not hit:
                misses["late"] = misses.get("late", 0) + 1
            self._stats = SessionStats(trials=self._stats.trials + 1, hits=self._stats.hits + hit,
                                       returns=self._stats.returns + hit, misses=misses,
                                       last_outcome={"index": self._stats.trials, "t_s": self._t_s, "hit": hit, "returned": hit,
                                                     "outcome": "return" if hit else "late",
                                                     "reason": None if hit else "late"})  # fmt: skip
            self._ball = None

    # --- snapshot ------------------------------------------------------------------------
    def _build(self) -> Snapshot:
        self._seq += 1
        T_pelvis = make_transform(np.eye(3), np.array([0.0, 0.0, 0.793]))
        R_opt = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
        T_cam = make_transform(R_opt, np.array([0.06, 0.0, 1.45]))
        robot = RobotView(q_joints=np.zeros(29), T_world_pelvis=T_pelvis, T_world_camera=T_cam)
        ball = pred = None
        plans = PlanView(current=None, fallback=None)
        swing = SwingView(phase="READY", progress=0.0, events=())
        z0 = float(self.params[HIT_PARAM])
        if self._ball is not None and self._measured:
            t0, p0, v0 = self._ball
            tau = self._t_s - t0
            p, v, t_b = ballistic_state(p0, v0, tau)
            sigma = 0.02 + 0.2 / (1 + len(self._measured))
            P = np.diag([sigma**2, (0.7 * sigma) ** 2, (0.4 * sigma) ** 2])
            ball = BallView(measured_world=np.array(self._measured[-60:]), rejected_world=np.zeros((0, 3)),
                            p_world=p, v_world=v, P_pos=P, confidence=0.9,
                            mahalanobis_sq=np.array(self._d2[-30:]), truth_world=p,
                            mahalanobis_t_s=np.array(self._d2_t[-30:]),
                            mahalanobis_accepted=np.array(self._d2[-30:]) < FAKE_GATE_D2)  # fmt: skip
            ts = np.linspace(tau, tau + 1.5, 76)
            traj = np.array([ballistic_state(p0, v0, t)[0] for t in ts])
            landing = ballistic_state(p0, v0, t_b)[0] if t_b > tau else None
            after = [(t, q) for t, q in zip(ts, traj) if t > t_b]
            rising = [(t, q) for t, q in after if q[2] >= z0]
            crossing = rising[0] if rising else (max(after, key=lambda a: a[1][2]) if after else None)
            pred = PredictionView(trajectory_world=traj, landing_world=landing, landing_t_s=None if landing is None else t0 + t_b,
                                  crossings_world=np.array([crossing[1]]) if crossing else np.zeros((0, 3)),
                                  hit_height_m=z0, export_ok=True, export_reasons=())  # fmt: skip
            if crossing is not None:
                t_hit, p_hit = crossing
                plan = InterceptPlan(
                    t_plan_s=self._t_s, t_hit_s=t0 + t_hit, p_world_hit=p_hit, v_world_hit=v,
                    p_world_base_des=np.array([p_hit[0] - 0.34, p_hit[1] + 0.70, 0.0]), psi_des_rad=0.1,
                    base_height_m=0.79, d_swing_world=np.array([1.0, 0, 0]), n_world_racket=np.array([1.0, 0, 0]),
                    R_world_racket=np.eye(3), racket_speed_mps=8.0, v_world_out=np.array([15.0, 0, 3]),
                    mode=SwingPhase.APPROACH, valid=True,
                )  # fmt: skip
                fallback = dataclasses.replace(plan, p_world_base_des=plan.p_world_base_des + [0.2, 0.1, 0.0], is_fallback=True)
                plans = PlanView(current=plan, fallback=fallback)
                lead = t0 + t_hit - self._t_s
                phase = "APPROACH" if lead > 0.42 else "COCK" if lead > 0.12 else "CONTACT" if lead > -0.12 else "FOLLOW_THROUGH"
                swing = SwingView(phase=phase, progress=0.5, events=())
        cam_rgb = np.full((96, 160, 3), 40, np.uint8)
        camera = CameraView(t_s=self._t_s, rgb=cam_rgb, box=(70.0, 40.0, 80.0, 50.0) if ball else None,
                            track_centre=(75.0, 45.0) if ball else None, confidence=0.9 if ball else None, scale=160 / 848)  # fmt: skip
        metrics = LoopMetrics(rates_hz={"control": self._rate_measured}, targets_hz={"control": self.rate_hz},
                              jitter_ms={"control": 0.5}, latency_ms_median=12.0, latency_ms_p99=20.0,
                              counters={"frames": self._seq}, real_time_factor=1.0)  # fmt: skip
        targets = TargetsView(T_world_head=make_transform(np.eye(3), [0.1, 0, 1.3]),
                              T_world_left_wrist=make_transform(rot_z(0.2), [0.2, 0.25, 0.9]),
                              T_world_right_wrist=make_transform(rot_z(-0.2), [0.3, -0.35, 1.0]),
                              base_height_m=0.79, nav_speed_mps=0.0, nav_mode="IDLE")  # fmt: skip
        return Snapshot(seq=self._seq, t_s=self._t_s, wall_time_s=time.time(), state=self._state, backend=self.backend,
                        realtime=True, robot=robot, ball=ball, prediction=pred, plans=plans, swing=swing,
                        targets=targets, camera=camera, stats=self._stats, metrics=metrics, params=dict(self.params),
                        errors=(), recording_path=None)  # fmt: skip
