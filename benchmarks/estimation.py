"""Estimation benchmark: filter and rollout cost, hit-point and hit-time error before the crossing.

Ball-machine trajectories (10-25 m/s from the opponent's baseline, bouncing before the robot)
are integrated with a fine RK4 reference, seen at the camera rate by a head camera through the
pinhole model and the D455 depth-noise model, filtered, and predicted forward.

Run: python benchmarks/estimation.py [--trials 300] [--seed 0] [--rate 90]
"""
from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from pipeline.estimation.dynamics import BallModel
from pipeline.estimation.ekf import BallFilter, EkfConfig, predict, update
from pipeline.estimation.prediction import PredictionConfig, rollout
from pipeline.frames import make_transform
from pipeline.perception.geometry import CameraIntrinsics, CameraMount, camera_point_to_measurement, d455_depth_sigma_m, measurement_to_world
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.physics_reference import rk4_trajectory  # noqa: E402  (independent reference physics)

LEADS_S = (0.5, 0.3, 0.1)
APEX_MARGIN_M = 0.15  # post-bounce apex at least this far above the hit plane


def time_filter(n: int = 20000) -> float:
    cfg = EkfConfig()
    x = np.array([10.0, 0.0, 1.0, -15.0, 0.0, 2.0])
    P = np.diag([1e-3] * 3 + [0.1] * 3)
    R = 1e-3 * np.eye(3)
    samples = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        pr = predict(x, P, 0.011, cfg)
        post = update(pr.x, pr.P, pr.x[:3] + 0.002, R)
        samples[i] = time.perf_counter() - t0
    del post
    return float(np.median(samples) * 1e6)


def time_rollout(n: int = 2000) -> float:
    model, cfg = BallModel(), PredictionConfig()
    x = np.array([15.0, 0.3, 1.2, -17.0, -0.2, 1.0])
    samples = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        rollout(0.0, x, model, cfg)
        samples[i] = time.perf_counter() - t0
    return float(np.median(samples) * 1e3)


def sample_launch(rng: np.random.Generator, model: BallModel, z0: float) -> np.ndarray | None:
    """A launch that bounces in x in [2, 10] m within |y| <= 1.5 m and rises through z0 after."""
    p = np.array([rng.uniform(23.0, 24.5), rng.uniform(-2.0, 2.0), rng.uniform(0.8, 1.2)])
    speed = rng.uniform(10.0, 25.0)
    target = np.array([rng.uniform(2.0, 10.0), rng.uniform(-1.5, 1.5)])
    azimuth = np.arctan2(target[1] - p[1], target[0] - p[0])
    for elevation in np.linspace(-0.05, 0.35, 41):
        v = speed * np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
        pred = rollout(0.0, np.concatenate([p, v]), model, PredictionConfig(hit_height_m=z0, horizon_s=3.0))
        if pred.landing is None:
            continue
        if pred.landing.p_world[0] > target[0]:  # not far enough yet: raise the elevation
            continue
        if not (2.0 <= pred.landing.p_world[0] <= 10.0 and abs(pred.landing.p_world[1]) <= 1.5):
            return None
        # The hit plane must be crossed well below the post-bounce apex: near the apex the
        # crossing point is ill-conditioned (a 1 cm height error moves it by decimetres).
        after = [c for c in pred.crossings if c.after_bounce and not c.descending]
        if after and after[0].v_world[2] ** 2 / (2 * model.gravity_mps2) >= APEX_MARGIN_M:
            return np.concatenate([p, v])
        return None
    return None


def observe(truth_t, truth_x, rate_hz, rng, intr, T_world_camera):
    """Camera measurements (t, p_world, R_world) of a reference trajectory."""
    T_camera_world = np.linalg.inv(T_world_camera)
    h = truth_t[1] - truth_t[0]
    stride = max(1, int(round(1.0 / (rate_hz * h))))
    out = []
    for k in range(0, len(truth_t), stride):
        p_cam = T_camera_world[:3, :3] @ truth_x[k, :3] + T_camera_world[:3, 3]
        if p_cam[2] < 0.4 or p_cam[2] > 20.0:
            continue
        u, v, z = camera_point_to_measurement(p_cam, intr)
        if not (0 <= u < intr.width and 0 <= v < intr.height):
            continue
        sz = d455_depth_sigma_m(z, focal_px=intr.fx)
        sig = (1.0, 1.0, sz)
        meas = (u + rng.normal(0, 1.0), v + rng.normal(0, 1.0), z + rng.normal(0, sz))
        if meas[2] <= 0.4:
            continue
        p_w, R_w = measurement_to_world(*meas, sig, intr, T_world_camera)
        out.append((truth_t[k], p_w, R_w))
    return out


def main(trials: int = 300, seed: int = 0, rate_hz: float = 90.0) -> None:
    rng = np.random.default_rng(seed)
    model = BallModel()
    pred_cfg = PredictionConfig()
    z0 = pred_cfg.hit_height_m
    intr = CameraIntrinsics.d455(848, 480)
    T_world_torso = make_transform(np.eye(3), np.array([0.0, 0.0, 0.79 + 0.044]))
    T_world_camera = T_world_torso @ CameraMount().T_parent_camera()
    bounce = (model.bounce_height_m, model.restitution, model.bounce_friction, model.grip_ratio)
    errors = {lead: ([], []) for lead in LEADS_S}
    used = 0
    attempts = 0
    while used < trials and attempts < trials * 20:
        attempts += 1
        x0 = sample_launch(rng, model, z0)
        if x0 is None:
            continue
        ts, xs = rk4_trajectory(x0, 2.5, k2=model.k2_per_m, h=5e-4, bounce=bounce)
        bounced = np.cumsum(np.r_[False, (xs[1:, 5] > 0) & (xs[:-1, 5] < 0)]) > 0
        k = next((i for i in range(1, len(ts)) if bounced[i] and (xs[i - 1, 2] - z0) * (xs[i, 2] - z0) <= 0), None)
        if k is None:
            continue
        frac = (z0 - xs[k - 1, 2]) / (xs[k, 2] - xs[k - 1, 2])
        t_cross = ts[k - 1] + frac * (ts[k] - ts[k - 1])
        p_cross = xs[k - 1, :3] + frac * (xs[k, :3] - xs[k - 1, :3])
        meas = observe(ts, xs, rate_hz, rng, intr, T_world_camera)
        used += 1
        filt = BallFilter(EkfConfig(model=model))
        mi = 0
        for lead in sorted(LEADS_S, reverse=True):
            t_now = t_cross - lead
            while mi < len(meas) and meas[mi][0] <= t_now:
                filt.step(*meas[mi])
                mi += 1
            est = filt.predict_to(t_now)
            if est is None:
                continue
            pred = rollout(est.t_s, est.x, model, pred_cfg)
            descending = xs[k, 5] < 0
            cand = [c for c in pred.crossings if c.descending == descending]
            if not cand:
                errors[lead][0].append(np.inf)
                errors[lead][1].append(np.inf)
                continue
            best = min(cand, key=lambda c: abs(c.t_s - t_cross))
            errors[lead][0].append(float(np.linalg.norm(best.p_world - p_cross)))
            errors[lead][1].append(abs(best.t_s - t_cross))
    print(f"# estimation benchmark, {time.strftime('%Y-%m-%d')}, {platform.machine()} {platform.processor() or ''} python {platform.python_version()}")
    print(f"predict+update median: {time_filter():.1f} us   (target <= 50 us)")
    print(f"rollout+crossings median: {time_rollout():.3f} ms (target <= 0.5 ms; horizon {pred_cfg.horizon_s} s, dt {pred_cfg.dt_s} s)")
    print(f"trajectories: {used} (10-25 m/s, bounce at x 2-10 m, |y| <= 1.5 m), camera {rate_hz:.0f} Hz, D455 noise, 1 px")
    print("lead [s] | hit-point error median / p90 [cm] | hit-time error median / p90 [ms] | n")
    for lead in LEADS_S:
        pe, te = np.array(errors[lead][0]), np.array(errors[lead][1])
        if pe.size == 0:
            print(f"{lead:.1f}      | no estimate")
            continue
        print(
            f"{lead:.1f}      | {np.median(pe) * 100:6.2f} / {np.percentile(pe, 90) * 100:6.2f}"
            f"                 | {np.median(te) * 1e3:6.2f} / {np.percentile(te, 90) * 1e3:6.2f}                | {pe.size}"
        )
    print("targets: hit-point median <= 3 cm at 0.3 s and <= 6 cm at 0.5 s; hit-time median <= 5 ms at 0.3 s")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rate", type=float, default=90.0)
    a = parser.parse_args()
    main(trials=a.trials, seed=a.seed, rate_hz=a.rate)
