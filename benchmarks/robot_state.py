"""Robot-state estimate against the simulator's truth: leg odometry + IMU from g1_debug on the sonic executor.

The sonic executor (stepping legs, planted feet) is driven with planner messages; every 20 ms (SONIC's 50 Hz
g1_debug) its g1_debug (simulated IMU and encoders, sim.sensors) goes into the pipeline's RobotStateEstimator,
started at the start spot. Printed: the drift of the estimated pelvis displacement against the true one
(issue 15: <= 1 % of the distance walked, <= 3 cm over a 10 s rally) and the head camera's orientation error
(<= 0.5 deg), for a straight 1 m/s walk and sim.gait_harness's 10 s rally, and the estimator's cost.
"""
from __future__ import annotations

import argparse
import math
import platform
import time

import numpy as np

from pipeline.frames import so3_log
from pipeline.planning.command import LocomotionMode
from pipeline.sonic.protocol import PlannerMessage
from sim.evaluation import G1_DEBUG_PERIOD_S, robot_state_estimator
from sim.gait_harness import rally_commands
from sim.sensors import SensorConfig
from sim.sonic_executor import SonicExecutor
from sim.world import SimWorld


def _message(v_world_xy: np.ndarray) -> PlannerMessage:
    speed = float(np.linalg.norm(v_world_xy))
    facing = np.array([1.0, 0.0, 0.0])
    if speed < 1e-6:
        return PlannerMessage(mode=int(LocomotionMode.IDLE), movement=np.zeros(3), facing=facing, speed=-1.0, height=-1.0)
    mode = LocomotionMode.SLOW_WALK if speed < 0.8 else LocomotionMode.WALK  # SONIC's gamepad bands
    return PlannerMessage(mode=int(mode), movement=np.array([*(v_world_xy / speed), 0.0]), facing=facing, speed=speed,
                          height=-1.0)  # fmt: skip


def run(world: SimWorld, commands, duration_s: float, seed: int) -> dict:
    """One session: drift [m], distance [m], camera orientation errors [deg], estimator cost [ms per sample]."""
    ex = SonicExecutor(world)
    ex.sensors.config = SensorConfig(seed=seed)
    world.reset()
    ex.reset()
    est = robot_state_estimator(world, ex)
    est.reset()
    p_est, p_true, cam_deg, cost = [], [], [], []
    while world.t_s < duration_s:
        ex.receive_message(_message(commands(world.t_s)), world.t_s)
        state = ex.g1_debug_state()
        t0 = time.perf_counter()
        e = est.update(state, world.t_s)
        T_cam = est.T_world_camera(world.t_s)
        cost.append(time.perf_counter() - t0)
        p_est.append(e.T_world_pelvis[:2, 3])
        p_true.append(world.base_pose()[:2, 3])
        cam_deg.append(math.degrees(float(np.linalg.norm(so3_log(T_cam[:3, :3].T @ world.head_camera_pose()[:3, :3])))))
        world.step(int(round(G1_DEBUG_PERIOD_S / world.timestep_s)), pre_step=ex.pre_step)
    p_est, p_true = np.array(p_est), np.array(p_true)
    drift = float(np.linalg.norm((p_est[-1] - p_est[0]) - (p_true[-1] - p_true[0])))
    distance = float(np.sum(np.linalg.norm(np.diff(p_true, axis=0), axis=1)))
    return {"drift_m": drift, "distance_m": distance, "camera_deg": np.array(cam_deg), "cost_ms": 1e3 * float(np.median(cost))}


def main(*, seeds: int = 2, walk_s: float = 6.0, rally: bool = True) -> None:
    world = SimWorld()
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}, G1 {world.info.g1_kind}")
    sessions = [("walk 1 m/s", lambda t: np.array([1.0, 0.0]) if t > 0.2 else np.zeros(2), walk_s)]
    if rally:
        sessions.append(("10 s rally", lambda t: rally_commands(t)[0], 10.0))
    for name, commands, duration in sessions:
        for seed in range(seeds):
            t0 = time.perf_counter()
            r = run(world, commands, duration, seed)
            cam = r["camera_deg"]
            print(f"{name}, seed {seed}: drift {100 * r['drift_m']:.2f} cm over {r['distance_m']:.2f} m "
                  f"({100 * r['drift_m'] / r['distance_m']:.2f} %); camera orientation error median / p95 / max "
                  f"{np.median(cam):.2f} / {np.percentile(cam, 95):.2f} / {cam.max():.2f} deg; estimator "
                  f"{r['cost_ms']:.2f} ms per sample; wall {time.perf_counter() - t0:.0f} s", flush=True)  # fmt: skip


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--walk-s", type=float, default=6.0)
    parser.add_argument("--no-rally", action="store_true")
    a = parser.parse_args()
    main(seeds=a.seeds, walk_s=a.walk_s, rally=not a.no_rally)
