"""Gait, feasibility and odometry figures: stance-foot slip, head-camera motion at 1 m/s, ZMP margins, odometry
drift and the cost per step.

    PYTHONPATH=. python benchmarks/gait.py --sequences 5 --duration-s 10
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

from pipeline.kinematics.g1 import G1Kinematics
from pipeline.perception.geometry import CameraMount
from sim.feasibility import FeasibilityMonitor
from sim.g1_model import resolve_g1_mjcf
from sim.gait import GaitGenerator
from sim.gait_harness import odometry_run, rally_commands, random_commands, walk

SIDES = ("left", "right")


def _roll_pitch(R: np.ndarray) -> tuple[float, float]:
    """Roll and pitch [rad] of a body-frame rotation (x forward, z up), ZYX convention."""
    return math.atan2(R[2, 1], R[2, 2]), -math.asin(max(-1.0, min(1.0, R[2, 0])))


def slip_and_camera(kin: G1Kinematics, speed_mps: float, duration_s: float, dt: float) -> None:
    gait = GaitGenerator(kin)
    samples = walk(gait, lambda t: (np.array([speed_mps, 0.0]), None), duration_s, dt=dt)
    q_ready = kin.ready_q()
    mount = CameraMount()
    anchors = {s: None for s in SIDES}
    slip = 0.0
    cams, ik = [], []
    for s in samples:
        q = gait.apply_legs(q_ready, s.gait.q_legs)
        poses = kin.forward(q, T_world_pelvis=s.gait.T_world_pelvis, frames=("left_ankle_roll_link", "right_ankle_roll_link"))
        for side in SIDES:
            if s.gait.stance not in ("double", side):
                anchors[side] = None
                continue
            p = poses[f"{side}_ankle_roll_link"][:3, 3]
            anchors[side] = p.copy() if anchors[side] is None else anchors[side]
            slip = max(slip, float(np.linalg.norm(p - anchors[side])))
        ik.append(s.gait.ik_error_m)
        if s.gait.t_s > 1.5:  # steady walking
            T_cam = s.gait.T_world_pelvis @ kin.T_pelvis_camera(q, mount)
            cams.append((s.gait.t_s, T_cam, s.ref.p_world_xy.copy()))
    z = np.array([c[1][2, 3] for c in cams])
    lateral = np.array([c[1][1, 3] - c[2][1] for c in cams])
    # Camera attitude: the optical frame turned back to the body convention (x forward, z up).
    R_body_optical = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    rp = np.array([_roll_pitch(c[1][:3, :3] @ R_body_optical.T) for c in cams])
    rp -= rp.mean(axis=0)
    print(f"walk {speed_mps:.1f} m/s for {duration_s:.1f} s: {samples[-1].gait.step_count} steps, "
          f"stance-foot slip (leg FK) max {slip * 1000:.2f} mm, leg IK error p99 {np.percentile(ik, 99) * 1000:.3f} mm "
          f"max {max(ik) * 1000:.2f} mm")  # fmt: skip
    print(f"  head camera (steady, t > 1.5 s): vertical p-p {np.ptp(z) * 100:.1f} cm, lateral p-p {np.ptp(lateral) * 100:.1f} cm, "
          f"pitch RMS {math.degrees(np.sqrt(np.mean(rp[:, 1] ** 2))):.2f} deg, roll RMS {math.degrees(np.sqrt(np.mean(rp[:, 0] ** 2))):.2f} deg")  # fmt: skip


def zmp_margins(kin: G1Kinematics, sequences: int, duration_s: float, dt: float) -> None:
    dists, falls, outside_frac, cost_gait, cost_feas = [], 0, [], [], []
    q_ready = kin.ready_q()
    for seed in range(sequences):
        gait = GaitGenerator(kin)
        mon = FeasibilityMonitor(kin)
        t0 = time.perf_counter()
        samples = walk(gait, random_commands(np.random.default_rng(seed), duration_s), duration_s, dt=dt)
        cost_gait.append((time.perf_counter() - t0) / len(samples))
        t0 = time.perf_counter()
        d = []
        for s in samples:
            st = mon.update(s.gait.t_s, s.gait.T_world_pelvis, gait.apply_legs(q_ready, s.gait.q_legs), s.gait.planted_feet())
            d.append(st.zmp_distance_m)
        cost_feas.append((time.perf_counter() - t0) / len(samples))
        d = np.array(d[3:])
        dists.append(d)
        outside_frac.append(float(np.mean(d > mon.config.zmp_margin_m)))
        falls += int(mon.fell)
    d = np.concatenate(dists)
    finite = d[np.isfinite(d)]
    print(f"ZMP over {sequences} random {duration_s:.0f} s command sequences (gait only, arms at the ready pose, {dt * 1000:.0f} ms steps):")
    print(f"  signed distance to the support polygon (negative = inside): median {np.median(finite) * 100:.1f} cm, "
          f"p05 {np.percentile(finite, 5) * 100:.1f} cm, p95 {np.percentile(finite, 95) * 100:.1f} cm; "
          f"airborne (no vertical load) {np.mean(~np.isfinite(d)) * 100:.1f} % of steps")  # fmt: skip
    print(f"  outside beyond the {mon.config.zmp_margin_m * 100:.0f} cm margin: {np.mean(outside_frac) * 100:.1f} % of steps; "
          f"falls (outside > {mon.config.max_outside_s:.2f} s): {falls} of {sequences}")  # fmt: skip
    print(f"  cost per step: gait {np.mean(cost_gait) * 1000:.2f} ms, feasibility {np.mean(cost_feas) * 1000:.2f} ms")


def odometry(kin: G1Kinematics, seeds: int) -> None:
    fwd = [odometry_run(kin, lambda t: (np.array([1.0, 0.0]), None), 6.0, s) for s in range(seeds)]
    rally = [odometry_run(kin, rally_commands, 10.0, s) for s in range(seeds)]
    pct = [100 * r.drift_m / r.distance_m for r in fwd]
    print(f"odometry (50 Hz g1_debug, BMI088-class IMU, {seeds} seeds): walk 1 m/s {fwd[0].distance_m:.1f} m: drift "
          f"{np.mean(pct):.2f} % mean, {max(pct):.2f} % max; 10 s rally ({rally[0].distance_m:.1f} m): drift "
          f"{np.mean([r.drift_m for r in rally]) * 100:.2f} cm mean, {max(r.drift_m for r in rally) * 100:.2f} cm max")  # fmt: skip
    cam = np.concatenate([r.camera_errors_deg for r in rally])
    print(f"  head-camera orientation error in the rally: median {np.median(cam):.2f} deg, p95 {np.percentile(cam, 95):.2f} deg, "
          f"max {cam.max():.2f} deg (IMU attitude error alone up to {max(r.imu_error_max_deg for r in rally):.2f} deg)")  # fmt: skip
    from pipeline.estimation.odometry import LegOdometry

    odo = LegOdometry(kin)
    odo.reset(np.eye(4), [1.0, 0.0, 0.0, 0.0])
    q = kin.ready_q()
    t0 = time.perf_counter()
    for k in range(1, 201):
        odo.update(k * 0.02, [1.0, 0.0, 0.0, 0.0], np.zeros(3), q, np.zeros(29))
    print(f"  cost per odometry update: {(time.perf_counter() - t0) / 200 * 1000:.2f} ms")


def main(*, sequences: int = 5, duration_s: float = 10.0, dt_s: float = 0.002, odometry_seeds: int = 3) -> None:
    kin = G1Kinematics.from_mjcf(resolve_g1_mjcf().path)
    slip_and_camera(kin, 1.0, 4.0, dt_s)
    zmp_margins(kin, sequences, duration_s, dt_s)
    odometry(kin, odometry_seeds)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequences", type=int, default=5)
    parser.add_argument("--duration-s", type=float, default=10.0)
    parser.add_argument("--dt-s", type=float, default=0.002)
    parser.add_argument("--odometry-seeds", type=int, default=3)
    args = parser.parse_args()
    main(sequences=args.sequences, duration_s=args.duration_s, dt_s=args.dt_s, odometry_seeds=args.odometry_seeds)
