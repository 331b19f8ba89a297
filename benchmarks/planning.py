"""Planning benchmark: planner cycle, swing step, task-space targets and SONIC encode times on a scripted rally ball."""
from __future__ import annotations

import argparse
import dataclasses
import platform
import time

import numpy as np

from pipeline.estimation.dynamics import BallModel
from pipeline.estimation.prediction import PredictionConfig, rollout
from pipeline.frames import make_transform, rot_z
from pipeline.kinematics.g1 import G1Kinematics
from pipeline.kinematics.reach import ReachConfig, build_reach_region
from pipeline.planning.base_motion import BaseMotionLimits, BasePose
from pipeline.planning.intercept import InterceptPlanner
from pipeline.planning.swing import SwingConfig, SwingStateMachine
from pipeline.planning.targets import TargetConfig, compute_task_command
from pipeline.robot import RACKET_CENTRE_IN_WRIST_M, SONIC_RIGHT_WRIST_OFFSET_M
from pipeline.sonic.mapping import task_command_to_planner
from pipeline.sonic.protocol import encode_planner
from sim.g1_model import resolve_g1_mjcf


def _us(samples: list[float]) -> str:
    a = np.asarray(samples) * 1e6
    return f"median {np.median(a):8.1f} us   p95 {np.percentile(a, 95):8.1f} us   max {a.max():8.1f} us"


def main(*, balls: int = 20, dt_s: float = 0.01, sigma_m: float = 0.01, seed: int = 0) -> None:
    """Stream noisy predictions of incoming balls through planner -> swing -> targets -> encode.

    balls: incoming balls, each planned every dt_s [s] from release until its last crossing;
    sigma_m: position jitter of the predicted crossings per cycle [m] (stands in for estimation
    noise); seed: random seed.
    """
    source = resolve_g1_mjcf()
    kin = G1Kinematics.from_mjcf(source.path)
    reach = build_reach_region(kin, ReachConfig(racket_offset_m=RACKET_CENTRE_IN_WRIST_M[0] - SONIC_RIGHT_WRIST_OFFSET_M[0]))
    rng = np.random.default_rng(seed)
    pred_cfg = PredictionConfig(horizon_s=2.0)
    target_cfg, swing_cfg, limits = TargetConfig(), SwingConfig(), BaseMotionLimits()
    t_plan, t_impact_cycles, t_swing, t_targets, t_encode = [], [], [], [], []
    valid_cycles = cycles = 0
    for _ in range(balls):
        # Released 14 m out, bouncing around x = 4 m, crossing z0 = 0.95 m near the robot's baseline.
        x0 = np.array([14.0, rng.uniform(-1.5, 0.5), 1.6, -14.0 + rng.uniform(-1, 1), rng.uniform(-0.6, 0.3), 2.5])
        pred = rollout(0.0, x0, BallModel(), pred_cfg)
        if not pred.crossings:
            continue
        planner, swing = InterceptPlanner(reach), SwingStateMachine()
        pose = BasePose(0.0, 0.0, 0.0)
        last = None
        for i in range(int(pred.crossings[-1].t_s / dt_s)):
            t = i * dt_s
            cycles += 1
            crossings = [
                dataclasses.replace(c, t_s=c.t_s + rng.normal(0, 0.002), p_world=c.p_world + rng.normal(0, sigma_m, 3) * [1, 1, 0])
                for c in pred.crossings
                if c.t_s > t
            ]  # fmt: skip
            t0 = time.perf_counter()
            plan = planner.update(t, crossings, pose, swing.phase, hit_height_m=pred_cfg.hit_height_m)
            t1 = time.perf_counter()
            status, _ = swing.step(t, plan, pose)
            t2 = time.perf_counter()
            T_world_pelvis = make_transform(rot_z(pose.yaw_rad), np.array([pose.x_m, pose.y_m, 0.79]))
            cmd = compute_task_command(plan, status, None, T_world_pelvis, target_cfg, swing=swing_cfg, limits=limits)
            t3 = time.perf_counter()
            encode_planner(task_command_to_planner(cmd))
            t4 = time.perf_counter()
            valid_cycles += int(plan.valid)
            remade = plan.valid and not plan.is_fallback and (last is None or plan.p_world_hit is not last.p_world_hit)
            (t_impact_cycles if remade else t_plan).append(t1 - t0)
            t_swing.append(t2 - t1)
            t_targets.append(t3 - t2)
            t_encode.append(t4 - t3)
            last = plan
            if plan.valid:  # a base that tracks its target at 2 m/s
                d = plan.p_world_base_des[:2] - pose.p_world_xy
                n = float(np.linalg.norm(d))
                step = d / n * min(n, 2.0 * dt_s) if n > 0 else np.zeros(2)
                pose = BasePose(pose.x_m + step[0], pose.y_m + step[1], plan.psi_des_rad)
    print(f"planning benchmark on {platform.processor() or platform.machine()}, python {platform.python_version()}, "
          f"G1 model: {source.kind}; {balls} balls, {cycles} cycles at {1 / dt_s:.0f} Hz ({valid_cycles} with a valid plan), "
          f"crossing jitter {sigma_m * 100:.0f} cm")  # fmt: skip
    print(f"planner cycle, plan kept (target <= 1 ms):     {_us(t_plan)}   (n={len(t_plan)})")
    print(f"planner cycle, plan (re)made with aiming:      {_us(t_impact_cycles)}   (n={len(t_impact_cycles)})")
    all_plan = t_plan + t_impact_cycles
    print(f"planner cycle, all:                            {_us(all_plan)}")
    print(f"swing state machine step:                      {_us(t_swing)}")
    print(f"task-space targets (compute_task_command):     {_us(t_targets)}")
    print(f"encode_planner(task_command_to_planner(cmd)):  {_us(t_encode)}   (target <= 100 us)")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--balls", type=int, default=20)
    parser.add_argument("--dt-s", type=float, default=0.01)
    parser.add_argument("--sigma-m", type=float, default=0.01)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    main(balls=args.balls, dt_s=args.dt_s, sigma_m=args.sigma_m, seed=args.seed)
