"""Estimation benchmark: hit-point and hit-time error before contact per ball class, filter and rollout cost.

Ball-machine launches (10-25 m/s from the opponent's baseline, bouncing at x 2-10 m before the
robot) are integrated by an independent reference (tests/spin_reference.py: drag, Magnus lift
with C_L = 1 / (2 + v / (r w)), spin decay, a rigid-body spin-slip bounce on the trial's court),
seen at the camera rate by the head camera through the pinhole model and the D455 depth-noise
model, filtered, and predicted forward. The contact is the first post-bounce rising crossing of
the hit plane z0; the error is the distance from the predicted crossing to the true one, at 0.5,
0.3 and 0.1 s before the true contact. The estimator is never told the trial's court or spin.

Ball classes (issue #17): flat on the nominal court (e 0.75, mu 0.6); flat on a court drawn from
the spread (e 0.70-0.82, mu 0-0.9); the paper's frictionless bounce (mu 0), given to the
estimator as parameters; 20-60 rev/s topspin; 20-60 rev/s slice (both on the nominal court).

Run: python benchmarks/estimation.py [--trials 40] [--seed 0] [--rate 90] [--hit-height 0.6] [--estimator paper]
"""
from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from pipeline.estimation.bounce import WIDE_COURT_SPREAD  # noqa: E402
from pipeline.estimation.dynamics import BallModel  # noqa: E402
from pipeline.estimation.ekf import BallFilter, EkfConfig, predict, update  # noqa: E402
from pipeline.estimation.prediction import PredictionConfig, rollout  # noqa: E402
from pipeline.frames import make_transform  # noqa: E402
from pipeline.perception.geometry import (  # noqa: E402
    CameraIntrinsics,
    CameraMount,
    camera_point_to_measurement,
    d455_depth_sigma_m,
    measurement_to_world,
)
from tests.spin_reference import spin_trajectory, topspin  # noqa: E402  (independent reference physics)

LEADS_S = (0.5, 0.3, 0.1)
APEX_MARGIN_M = 0.15  # post-bounce apex at least this far above the hit plane (a crossing near the apex is ill-posed)
NOMINAL_COURT = (0.75, 0.6)
CLASSES = ("flat", "flat_court_spread", "frictionless_given", "topspin", "slice")


def time_filter(cfg: EkfConfig, n: int = 20000) -> float:
    """Median predict + update [us] of one 90 Hz step."""
    x = np.zeros(cfg.state_dim)
    x[:6] = (10.0, 0.0, 1.0, -15.0, 0.0, 2.0)
    P = np.diag([1e-3] * 3 + [0.1] * 3 + [100.0] * (cfg.state_dim - 6))
    R = 1e-3 * np.eye(3)
    samples = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        pr = predict(x, P, 0.011, cfg)
        update(pr.x, pr.P, pr.x[:3] + 0.002, R)
        samples[i] = time.perf_counter() - t0
    return float(np.median(samples) * 1e6)


def time_filter_step(cfg: EkfConfig, n: int = 3000) -> float:
    """Median BallFilter.step [us] on a 90 Hz track (both hypotheses when spin is on)."""
    filt = BallFilter(cfg)
    R = 1e-4 * np.eye(3)
    samples = np.empty(n)
    x = np.array([20.0, 0.0, 1.5, -15.0, 0.0, 2.0])
    for i in range(n):
        t = (i % 60) / 90.0
        if i % 60 == 0:
            filt.reset()
        z = x[:3] + x[3:] * t + np.array([0.0, 0.0, -4.9 * t * t])
        t0 = time.perf_counter()
        filt.step(t + i // 60 * 10.0, z, R)
        samples[i] = time.perf_counter() - t0
    return float(np.median(samples) * 1e6)


def time_rollout(spin: bool, n: int = 2000) -> float:
    """Median rollout + crossings [ms] over the default horizon, with one bounce."""
    model, cfg = BallModel(), PredictionConfig()
    x = np.array([15.0, 0.3, 1.2, -17.0, -0.2, 1.0] + ([0.0, -200.0, 0.0] if spin else []))
    samples = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        rollout(0.0, x, model, cfg)
        samples[i] = time.perf_counter() - t0
    return float(np.median(samples) * 1e3)


def sample_launch(rng: np.random.Generator, rev_per_s: float, z0: float) -> np.ndarray | None:
    """A launch [p, v, w] (9,) aimed (with the estimator's nominal model) to bounce at x in [2, 10] m, |y| <= 1.5 m."""
    p = np.array([rng.uniform(23.0, 24.5), rng.uniform(-2.0, 2.0), rng.uniform(0.8, 1.2)])
    speed = rng.uniform(10.0, 25.0)
    target = np.array([rng.uniform(2.0, 10.0), rng.uniform(-1.5, 1.5)])
    azimuth = np.arctan2(target[1] - p[1], target[0] - p[0])
    model = BallModel()
    aim_cfg = PredictionConfig(hit_height_m=z0, horizon_s=3.0, dt_s=0.02)
    for elevation in np.linspace(-0.05, 0.45, 51):
        v = speed * np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
        x = np.concatenate([p, v, topspin(v, rev_per_s)])
        pred = rollout(0.0, x, model, aim_cfg)
        if pred.landing is None or pred.landing.p_world[0] > target[0]:
            continue  # not far enough yet: raise the elevation
        if 2.0 <= pred.landing.p_world[0] <= 10.0 and abs(pred.landing.p_world[1]) <= 1.5:
            return x
        return None
    return None


def true_contact(ts: np.ndarray, xs: np.ndarray, z0: float) -> tuple[float, np.ndarray] | None:
    """First post-bounce rising crossing of z0 of the reference, if its apex clears z0 by the margin."""
    up = np.r_[False, (xs[1:, 5] > 0) & (xs[:-1, 5] < 0)]
    if not up.any():
        return None
    b = int(np.argmax(up))
    if xs[b, 5] ** 2 / (2 * 9.81) + xs[b, 2] < z0 + APEX_MARGIN_M:
        return None
    for k in range(b + 1, len(ts)):
        if xs[k - 1, 2] < z0 <= xs[k, 2]:
            frac = (z0 - xs[k - 1, 2]) / (xs[k, 2] - xs[k - 1, 2])
            return ts[k - 1] + frac * (ts[k] - ts[k - 1]), xs[k - 1, :3] + frac * (xs[k, :3] - xs[k - 1, :3])
        if xs[k, 5] < 0:
            return None
    return None


def observe(truth_t, truth_x, rate_hz, rng, intr, T_world_camera, noise_scale=1.0):
    """Camera measurements (t, p_world, R_world) of a reference trajectory: pixel noise 1 px, D455 depth noise.

    noise_scale scales the noise drawn (0: exact measurements), not the R handed to the filter.
    """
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
        meas = (u + noise_scale * rng.normal(0, 1.0), v + noise_scale * rng.normal(0, 1.0), z + noise_scale * rng.normal(0, sz))
        if meas[2] <= 0.4:
            continue
        p_w, R_w = measurement_to_world(*meas, (1.0, 1.0, sz), intr, T_world_camera)
        out.append((truth_t[k], p_w, R_w))
    return out


def trial_setup(cls: str, rng: np.random.Generator, base: EkfConfig) -> tuple[float, tuple[float, float], EkfConfig]:
    """(spin rev/s, the trial's true court (e, mu), the estimator's config) of one trial of a class."""
    if cls == "flat":
        return 0.0, NOMINAL_COURT, base
    if cls == "flat_court_spread":  # the estimator is told the spread (not the court): WIDE_COURT_SPREAD
        court = (rng.uniform(0.70, 0.82), rng.uniform(0.0, 0.9))
        return 0.0, court, base if base.court is None else dataclasses.replace(base, court=WIDE_COURT_SPREAD)
    if cls == "frictionless_given":  # the paper's model: the court is given to the estimator as parameters
        model = dataclasses.replace(base.model, bounce_friction=0.0)
        return 0.0, (0.75, 0.0), dataclasses.replace(base, model=model, court=None)
    if cls == "topspin":
        return rng.uniform(20.0, 60.0), NOMINAL_COURT, base
    if cls == "slice":
        return -rng.uniform(20.0, 60.0), NOMINAL_COURT, base
    raise ValueError(f"unknown ball class {cls!r}; choose from {CLASSES}")


def run_class(cls: str, trials: int, rng: np.random.Generator, base: EkfConfig, z0: float, rate_hz: float,
              noise_scale: float = 1.0):
    intr = CameraIntrinsics.d455(848, 480)
    T_world_torso = make_transform(np.eye(3), np.array([0.0, 0.0, 0.79 + 0.044]))
    T_world_camera = T_world_torso @ CameraMount().T_parent_camera()
    pred_cfg = PredictionConfig(hit_height_m=z0)
    pos_err = {lead: [] for lead in LEADS_S}
    time_err = {lead: [] for lead in LEADS_S}
    used = attempts = 0
    while used < trials and attempts < trials * 30:
        attempts += 1
        rev, court, cfg = trial_setup(cls, rng, base)
        x0 = sample_launch(rng, rev, z0)
        if x0 is None:
            continue
        ts, xs = spin_trajectory(x0, 2.5, court=court)
        contact = true_contact(ts, xs, z0)
        if contact is None:
            continue
        t_cross, p_cross = contact
        meas = observe(ts, xs, rate_hz, rng, intr, T_world_camera, noise_scale)
        used += 1
        filt = BallFilter(cfg)
        mi = 0
        for lead in sorted(LEADS_S, reverse=True):
            t_now = t_cross - lead
            while mi < len(meas) and meas[mi][0] <= t_now:
                filt.step(*meas[mi])
                mi += 1
            est = filt.predict_to(t_now)
            if est is None:
                pos_err[lead].append(np.inf)
                time_err[lead].append(np.inf)
                continue
            pred = rollout(est.t_s, est.x, cfg.model, pred_cfg, bounces_so_far=est.bounces)
            cand = [c for c in pred.crossings if c.after_bounce and not c.descending and c.height_m == z0]
            if not cand:
                pos_err[lead].append(np.inf)
                time_err[lead].append(np.inf)
                continue
            pos_err[lead].append(float(np.linalg.norm(cand[0].p_world - p_cross)))
            time_err[lead].append(abs(cand[0].t_s - t_cross))
    return used, pos_err, time_err


ESTIMATORS = {
    "default": EkfConfig(),
    "no-spin": EkfConfig(spin=False),  # court spread kept
    "paper": EkfConfig(spin=False, court=None),  # main before issue #17: 6 states, fixed bounce inflation
}


def main(trials: int = 40, seed: int = 0, rate_hz: float = 90.0, hit_height_m: float = 0.6, estimator: str = "default",
         classes: tuple[str, ...] = CLASSES, noise_scale: float = 1.0) -> None:
    base = ESTIMATORS[estimator]
    spin = base.spin
    print(f"# estimation benchmark, {time.strftime('%Y-%m-%d')}, {platform.machine()} {platform.processor() or ''} "
          f"python {platform.python_version()}; estimator {estimator}")
    print(f"predict+update median: {time_filter(base):.1f} us (spin {'on' if spin else 'off'}); "
          f"paper's 6-state: {time_filter(EkfConfig(spin=False)):.1f} us")
    print(f"BallFilter.step median: {time_filter_step(base):.1f} us (this estimator); "
          f"paper's: {time_filter_step(ESTIMATORS['paper']):.1f} us")
    print(f"rollout+crossings median: {time_rollout(spin=True):.3f} ms with spin, {time_rollout(spin=False):.3f} ms without "
          f"(horizon {PredictionConfig().horizon_s} s, dt {PredictionConfig().dt_s} s)")
    print(f"camera {rate_hz:.0f} Hz, D455 depth noise, 1 px (noise x {noise_scale:g}); contact = first post-bounce rising crossing of z0 = {hit_height_m} m")
    print("class               | n  | hit-point median / p90 [cm] at 0.5 | 0.3 | 0.1 s    | hit-time median [ms] at 0.5 | 0.3 | 0.1 s")
    for i, cls in enumerate(classes):
        rng = np.random.default_rng([seed, i])
        used, pe, te = run_class(cls, trials, rng, base, hit_height_m, rate_hz, noise_scale)
        cells = " | ".join(f"{np.median(pe[l]) * 100:5.1f} / {np.percentile(pe[l], 90) * 100:5.1f}" for l in LEADS_S)
        tcells = " | ".join(f"{np.median(te[l]) * 1e3:5.1f}" for l in LEADS_S)
        print(f"{cls:19s} | {used:2d} | {cells} | {tcells}", flush=True)
    print("targets: flat <= 3 cm @0.3 s and <= 2 cm @0.1 s on any court; spin <= 5 cm @0.3 s; hit-time <= 5 ms @0.3 s")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=40, help="launches per ball class")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rate", type=float, default=90.0, help="camera rate [Hz]")
    parser.add_argument("--hit-height", type=float, default=0.6, help="hit plane z0 [m]")
    parser.add_argument("--estimator", choices=sorted(ESTIMATORS), default="default",
                        help="default (spin + court spread), no-spin (court spread only), paper (neither: main before #17)")
    parser.add_argument("--noise-scale", type=float, default=1.0,
                        help="scale of the measurement noise drawn (0: exact measurements; the filter's R is unchanged)")
    parser.add_argument("--classes", default=",".join(CLASSES), help=f"comma-separated subset of {','.join(CLASSES)}")
    a = parser.parse_args()
    main(trials=a.trials, seed=a.seed, rate_hz=a.rate, hit_height_m=a.hit_height, estimator=a.estimator,
         classes=tuple(c for c in a.classes.split(",") if c), noise_scale=a.noise_scale)
