"""Executor benchmark: the envelope the sonic executor realises (base step response, peak speed and acceleration), the
arm's tracking lag, the stepping legs in MuJoCo (stance-foot skate, head-camera motion at 1 m/s), the whole-body ZMP
margin and falls over random command sequences, and the real-time factor of the executor, beside the ideal one.

    PYTHONPATH=. python benchmarks/executor.py --seeds 20 --sequences 100 --sequence-s 20
    PYTHONPATH=. python benchmarks/executor.py --speed-only --repeats 3     (only the real-time factors)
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
    return executor_speed(kind, duration_s)[0]


def executor_speed(kind: str, duration_s: float = 4.0) -> tuple[float, float]:
    """``real_time_factor``'s run: sim seconds per wall second and per second of this process's CPU time (on a shared
    machine the CPU figure leaves out the time other jobs held the core)."""
    from sim.executor_params import make_executor
    from sim.world import SimWorld

    world = SimWorld()
    ex = make_executor(kind, world)
    ex.reset()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    while world.t_s < duration_s - 1e-9:
        t = world.t_s
        wrist = [0.3 + 0.12 * math.sin(2 * math.pi * 1.2 * t), -0.25, 0.1]
        msg = PlannerMessage(mode=2, movement=np.array([math.cos(t), math.sin(t), 0.0]), facing=np.array([1.0, 0.0, 0.0]),
                             speed=1.2, vr_position=np.array([0.25, 0.2, 0.1, *wrist, 0.05, 0.0, 0.45]),
                             vr_orientation=np.tile([1.0, 0.0, 0.0, 0.0], 3))  # fmt: skip
        ex.receive(encode_planner(msg), t)
        world.step(10, pre_step=ex.pre_step)
    return duration_s / (time.perf_counter() - wall0), duration_s / (time.process_time() - cpu0)


def _attitude_rp(R: np.ndarray) -> tuple[float, float]:
    """Roll and pitch [rad] (ZYX) of a camera in the OpenCV optical convention, turned back to x forward, z up."""
    R_body = R @ np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]).T
    return math.atan2(R_body[2, 1], R_body[2, 2]), -math.asin(max(-1.0, min(1.0, R_body[2, 0])))


def walk_in_mujoco(speed_mps: float = 1.0, duration_s: float = 5.0) -> dict:
    """WALK forward at ``speed_mps`` in the sonic executor: stance-foot slip from MuJoCo's own ankle poses, and the head
    camera's motion once walking is steady (after 2 s): vertical and lateral peak-to-peak, pitch and roll RMS."""
    from sim.executor_params import make_executor
    from sim.world import SimWorld

    world = SimWorld()
    ex = make_executor("sonic", world)
    ex.reset()
    body = {s: world.model.body(f"{s}_ankle_roll_link").id for s in ("left", "right")}
    msg = encode_planner(PlannerMessage(mode=2, movement=np.array([1.0, 0.0, 0.0]), facing=np.array([1.0, 0.0, 0.0]),
                                        speed=speed_mps))  # fmt: skip
    anchors, slip, cams = {"left": None, "right": None}, 0.0, []
    while world.t_s < duration_s - 1e-9:
        ex.receive(msg, world.t_s)
        for _ in range(10):
            world.step(1, pre_step=ex.pre_step)
            st = ex.gait_state
            for side in anchors:
                if st.stance not in ("double", side):
                    anchors[side] = None
                    continue
                p = world.data.xpos[body[side]].copy()
                anchors[side] = p if anchors[side] is None else anchors[side]
                slip = max(slip, float(np.linalg.norm(p - anchors[side])))
            if world.t_s > 2.0:
                cams.append((world.head_camera_pose(), ex.base.p_xy.copy()))
    z = np.array([T[2, 3] for T, _ in cams])
    lateral = np.array([T[1, 3] - p[1] for T, p in cams])
    rp = np.array([_attitude_rp(T[:3, :3]) for T, _ in cams])
    rp -= rp.mean(axis=0)
    return {"slip_m": slip, "steps": ex.gait_state.step_count, "cam_vertical_pp_m": float(np.ptp(z)),
            "cam_lateral_pp_m": float(np.ptp(lateral)), "cam_pitch_rms_deg": math.degrees(float(np.sqrt(np.mean(rp[:, 1] ** 2)))),
            "cam_roll_rms_deg": math.degrees(float(np.sqrt(np.mean(rp[:, 0] ** 2))))}  # fmt: skip


def random_sequence(seed: int, duration_s: float) -> dict:
    """A random 20 s command sequence inside the envelope (WALK/RUN/IDLE, any direction, speeds up to the 2 m/s cap,
    headings within +/-90 deg, held 0.5-2 s) with forehand-like right-arm swings (wrist target +/-0.25 m at 1 Hz, the
    pipeline's normal swing speed) in the sonic executor: the fall monitor's ZMP distance every 2 ms, falls, the
    first fall time."""
    from sim.executor_params import make_executor
    from sim.world import SimWorld

    rng = np.random.default_rng(seed)
    world = SimWorld()
    ex = make_executor("sonic", world)
    ex.reset()
    t_next, msg_fields, dists = 0.0, None, []
    while world.t_s < duration_s - 1e-9:
        t = world.t_s
        if t >= t_next:
            t_next = t + rng.uniform(0.5, 2.0)
            mode = int(rng.choice([0, 2, 2, 3]))
            direction = rng.uniform(-math.pi, math.pi)
            heading = rng.uniform(-math.pi / 2, math.pi / 2)
            msg_fields = (mode, np.array([math.cos(direction), math.sin(direction), 0.0]),
                          np.array([math.cos(heading), math.sin(heading), 0.0]), float(rng.uniform(0.3, 2.0)))  # fmt: skip
        mode, movement, facing, speed = msg_fields
        wrist = [0.3 + 0.25 * math.sin(2 * math.pi * t), -0.3, 0.1 + 0.1 * math.cos(2 * math.pi * t)]
        msg = PlannerMessage(mode=mode, movement=movement, facing=facing, speed=speed,
                             vr_position=np.array([0.25, 0.2, 0.1, *wrist, 0.05, 0.0, 0.45]),
                             vr_orientation=np.tile([1.0, 0.0, 0.0, 0.0], 3))  # fmt: skip
        ex.receive(encode_planner(msg), t)
        for _ in range(5):
            world.step(2, pre_step=ex.pre_step)
            if ex.feasibility_state is not None:
                dists.append(ex.feasibility_state.zmp_distance_m)
    return {"dist_m": np.array(dists), "fell": ex.fell, "fall_time_s": ex.fall_time_s,
            "margin_m": ex.monitor.config.zmp_margin_m}  # fmt: skip


def _sequence_job(args: tuple[int, float]) -> dict:
    return random_sequence(*args)


def main(*, seeds: int = 20, sequences: int = 100, sequence_s: float = 20.0, workers: int = 1) -> dict:
    """workers: processes for the random sequences (each sequence is seeded alone, so the figures do not
    depend on it)."""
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
    w = walk_in_mujoco()
    rows["walk"] = w
    print(f"sonic executor, WALK 1.0 m/s for 5 s ({w['steps']} steps): stance-foot slip (MuJoCo ankle poses) max "
          f"{w['slip_m'] * 1e3:.2f} mm; head camera (t > 2 s): vertical p-p {w['cam_vertical_pp_m'] * 100:.1f} cm, lateral p-p "
          f"{w['cam_lateral_pp_m'] * 100:.1f} cm, pitch RMS {w['cam_pitch_rms_deg']:.2f} deg, roll RMS {w['cam_roll_rms_deg']:.2f} deg")  # fmt: skip
    if sequences > 0:
        jobs = [(seed, sequence_s) for seed in range(sequences)]
        if workers > 1:
            import multiprocessing

            with multiprocessing.get_context("spawn").Pool(workers) as pool:
                runs = pool.map(_sequence_job, jobs)
        else:
            runs = [_sequence_job(j) for j in jobs]
        d = np.concatenate([r["dist_m"] for r in runs])
        finite = d[np.isfinite(d)]
        falls = [r for r in runs if r["fell"]]
        margin = runs[0]["margin_m"]
        rows["zmp"] = {"sequences": sequences, "falls": len(falls), "outside_frac": float(np.mean(d > margin))}
        print(f"ZMP over {sequences} random {sequence_s:.0f} s sequences in the sonic executor (arms swinging): signed distance to "
              f"the support polygon median {np.median(finite) * 100:.1f} cm, p05 {np.percentile(finite, 5) * 100:.1f} cm, p95 "
              f"{np.percentile(finite, 95) * 100:.1f} cm; outside beyond the {margin * 100:.0f} cm margin {np.mean(d > margin):.1%} "
              f"of samples, airborne {np.mean(~np.isfinite(d)):.1%}; falls {len(falls)} of {sequences}"
              + (f", first fall at median {np.median([r['fall_time_s'] for r in falls]):.2f} s" if falls else ""))  # fmt: skip
    for kind in ("sonic", "ideal"):
        rtf = real_time_factor(kind)
        rows[f"rtf_{kind}"] = rtf
        print(f"{kind} executor alone (walk + arm sweep, 100 Hz commands): real-time factor {rtf:.2f}x")
    return rows


def speed(repeats: int = 3) -> dict:
    """Only the real-time factors: each executor ``repeats`` times, on the wall clock and on CPU time."""
    rows = {}
    for kind in ("sonic", "ideal"):
        runs = [executor_speed(kind) for _ in range(repeats)]
        rows[kind] = runs
        print(f"{kind} executor alone (walk + arm sweep, 100 Hz commands, 4 s): real-time factor wall "
              f"{' '.join(f'{w:.2f}' for w, _ in runs)}x (best {max(w for w, _ in runs):.2f}x), on CPU time "
              f"{' '.join(f'{c:.2f}' for _, c in runs)}x")  # fmt: skip
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=20, help="jitter seeds of the step responses")
    parser.add_argument("--sequences", type=int, default=100, help="random command sequences of the ZMP statistics")
    parser.add_argument("--sequence-s", type=float, default=20.0, help="duration of each random sequence [s]")
    parser.add_argument("--speed-only", action="store_true", help="only the executors' real-time factors")
    parser.add_argument("--workers", type=int, default=1, help="processes for the random sequences")
    parser.add_argument("--repeats", type=int, default=3, help="runs per executor of --speed-only")
    a = parser.parse_args()
    if a.speed_only:
        print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
        speed(a.repeats)
    else:
        main(seeds=a.seeds, sequences=a.sequences, sequence_s=a.sequence_s, workers=a.workers)
