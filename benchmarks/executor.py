"""Executor benchmark: the envelope the sonic executor realises (base step response, peak speed and acceleration), the
arm's tracking lag, and the real-time factor of the executor, beside the ideal one.

Rows of issue #15 that need stepping legs (foot skate, head-camera gait motion, ZMP margin and falls) belong to
those modules and are not measured here.
"""
from __future__ import annotations

import argparse
import math
import platform
import time

import numpy as np

from pipeline.sonic.protocol import PlannerMessage, encode_planner
from sim.executor_calibration import tracking_lag_s
from sim.sonic_base import SonicBase, SonicBaseConfig

DT = 0.001


def _walk(direction: tuple[float, float], speed: float, mode: int = 2) -> PlannerMessage:
    return PlannerMessage(mode=mode, movement=np.array([*direction, 0.0]), facing=np.array([1.0, 0.0, 0.0]), speed=speed)


def step_response(direction: tuple[float, float], speed: float, seed: int, duration_s: float = 4.0, mode: int = 2) -> dict:
    """A command of `speed` along `direction` (pelvis frame, facing +x) from rest, sent at 100 Hz from t = 0."""
    base = SonicBase(SonicBaseConfig(seed=seed))
    n = int(duration_s / DT)
    d = np.array(direction, float)
    v = np.zeros(n)
    msg = _walk(direction, speed, mode)
    for k in range(n):
        if k % 10 == 0:
            base.receive(msg, k * DT)
        base.step(k * DT, DT)
        v[k] = float(base.v_xy @ d)
    t = (np.arange(n) + 1) * DT
    target = min(speed, base.config.band(mode)[1], base.config.max_speed_mps)
    t10 = t[np.argmax(v >= 0.1 * target)]
    t90 = t[np.argmax(v >= 0.9 * target)]
    t50 = t[np.argmax(v >= 0.5 * target)]
    a = np.diff(v) / DT
    return {"delay_s": float(t10), "t50_s": float(t50), "rise_s": float(t90 - t10),
            "overshoot": float(v.max() / target - 1.0), "peak_speed_mps": float(v.max()), "peak_accel_mps2": float(a.max())}  # fmt: skip


def arm_lag(kind: str, freq_hz: float = 1.2, duration_s: float = 3.0) -> tuple[float | None, float]:
    """Tracking lag [s] (negative: the joints lead their 50 Hz targets) and RMS error [rad] of the right arm's joints
    during a sweep of the right wrist target (freq_hz, +/-12 cm forward, +/-8 cm up, standing)."""
    from sim.executor_params import make_executor
    from sim.world import SimWorld

    world = SimWorld()
    ex = make_executor(kind, world)
    ex.reset()
    ts, qs, qts = [], [], []
    while world.t_s < duration_s - 1e-9:
        t = world.t_s
        wrist = [0.3 + 0.12 * math.sin(2 * math.pi * freq_hz * t), -0.25, 0.1 + 0.08 * math.cos(2 * math.pi * freq_hz * t)]
        msg = PlannerMessage(mode=0, movement=np.zeros(3), facing=np.array([1.0, 0.0, 0.0]),
                             vr_position=np.array([0.25, 0.2, 0.1, *wrist, 0.05, 0.0, 0.45]),
                             vr_orientation=np.tile([1.0, 0.0, 0.0, 0.0], 3))  # fmt: skip
        ex.receive(encode_planner(msg), t)
        world.step(2, pre_step=ex.pre_step)
        if t > 0.5:  # past the first swing-in
            ts.append(world.t_s)
            qs.append(world.joint_q()[22:29])
            qts.append(ex.q_target[22:29].copy())
    q, qt = np.array(qs), np.array(qts)
    return tracking_lag_s(np.array(ts), qt, q), float(np.sqrt(np.mean((q - qt) ** 2)))


def real_time_factor(kind: str, duration_s: float = 4.0) -> float:
    """Sim seconds per wall second of the executor alone (walking and sweeping the arm, 100 Hz commands)."""
    from sim.executor_params import make_executor
    from sim.world import SimWorld

    world = SimWorld()
    ex = make_executor(kind, world)
    ex.reset()
    wall0 = time.perf_counter()
    while world.t_s < duration_s - 1e-9:
        t = world.t_s
        wrist = [0.3 + 0.12 * math.sin(2 * math.pi * 1.2 * t), -0.25, 0.1]
        msg = PlannerMessage(mode=2, movement=np.array([math.cos(t), math.sin(t), 0.0]), facing=np.array([1.0, 0.0, 0.0]),
                             speed=1.2, vr_position=np.array([0.25, 0.2, 0.1, *wrist, 0.05, 0.0, 0.45]),
                             vr_orientation=np.tile([1.0, 0.0, 0.0, 0.0], 3))  # fmt: skip
        ex.receive(encode_planner(msg), t)
        world.step(10, pre_step=ex.pre_step)
    return duration_s / (time.perf_counter() - wall0)


def main(*, seeds: int = 20) -> dict:
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    rows = {}
    for name, direction in (("forward", (1.0, 0.0)), ("sideways", (0.0, 1.0)), ("backward", (-1.0, 0.0))):
        runs = [step_response(direction, 1.5, seed) for seed in range(seeds)]
        med = {k: float(np.median([r[k] for r in runs])) for k in runs[0]}
        spread = {k: (float(np.min([r[k] for r in runs])), float(np.max([r[k] for r in runs]))) for k in ("delay_s",)}
        rows[name] = med
        print(f"sonic base, 1.5 m/s WALK step {name:8s} (median of {seeds} jitter seeds): delay to 10 % "
              f"{med['delay_s'] * 1e3:.0f} ms (range {spread['delay_s'][0] * 1e3:.0f}-{spread['delay_s'][1] * 1e3:.0f}), "
              f"to 50 % {med['t50_s'] * 1e3:.0f} ms, rise 10-90 % {med['rise_s'] * 1e3:.0f} ms, overshoot "
              f"{med['overshoot']:.1%}, peak {med['peak_speed_mps']:.2f} m/s, peak accel {med['peak_accel_mps2']:.2f} m/s^2")  # fmt: skip
    run = step_response((1.0, 0.0), 3.0, 0, mode=3)
    print(f"sonic base, RUN 3.0 m/s forward: peak {run['peak_speed_mps']:.2f} m/s (the G1's 2.0 cap), "
          f"peak accel {run['peak_accel_mps2']:.2f} m/s^2")  # fmt: skip
    for freq in (1.2, 3.0):
        for kind in ("sonic", "ideal"):
            lag, rms = arm_lag(kind, freq)
            rows[f"arm_{kind}_{freq}"] = {"lag_s": lag, "rms_rad": rms}
            print(f"{kind} executor, right arm vs its 50 Hz targets (wrist sweep {freq} Hz): lag "
                  f"{'n/a' if lag is None else f'{lag * 1e3:.1f} ms'}, RMS error {rms:.3f} rad")  # fmt: skip
    for kind in ("sonic", "ideal"):
        rtf = real_time_factor(kind)
        rows[f"rtf_{kind}"] = rtf
        print(f"{kind} executor alone (walk + arm sweep, 100 Hz commands): real-time factor {rtf:.2f}x")
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=20, help="jitter seeds of the step responses")
    main(seeds=parser.parse_args().seeds)
