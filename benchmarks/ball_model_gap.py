"""How far the simulated ball (spin, court spread) leaves the estimator's model, from the exact launch state.

For ball-machine launches, the simulator's truth (sim.ball.fly_ball: drag, Magnus lift, spin decay, the
spin-slip bounce on the launch's drawn court) and the estimator's own model (pipeline.estimation.dynamics:
drag, no spin, slide-or-grip bounce with its e and mu) are both flown by RK4 from the true release state,
with no measurement noise, to the first post-bounce rising crossing of z0. The gap there (hit-point distance
and hit-time difference) is the model error a perfect filter that stopped learning at release would make:
an upper bound of what the estimator must re-learn from the post-bounce measurements.
"""
from __future__ import annotations

import argparse

import numpy as np

from pipeline.estimation.dynamics import BallModel, ball_acceleration, bounce_velocity
from sim.ball import fly_ball
from sim.ball_machine import SPIN_CLASSES, BallMachine


def _model_crossing(p0: np.ndarray, v0: np.ndarray, model: BallModel, z0_m: float, dt_s: float = 1e-3,
                    t_max_s: float = 4.0) -> tuple[float, np.ndarray] | None:  # fmt: skip
    """The estimator's model flown by RK4: (t, p) of the first rising crossing of z0 after the first bounce."""
    x = np.concatenate([p0, v0]).astype(float)

    def f(s: np.ndarray) -> np.ndarray:
        return np.concatenate([s[3:], ball_acceleration(s[3:], model)])

    bounced = False
    for i in range(int(t_max_s / dt_s)):
        k1 = f(x)
        k2 = f(x + 0.5 * dt_s * k1)
        k3 = f(x + 0.5 * dt_s * k2)
        k4 = f(x + dt_s * k3)
        x_new = x + dt_s / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        if not bounced and x_new[2] <= model.bounce_height_m and x_new[5] < 0:
            x_new[3:] = bounce_velocity(x_new[3:], model)
            x_new[2] = model.bounce_height_m
            bounced = True
        elif bounced and x[2] < z0_m <= x_new[2]:
            s = (z0_m - x[2]) / (x_new[2] - x[2])
            return (i + s) * dt_s, x[:3] + s * (x_new[:3] - x[:3])
        x = x_new
    return None


def _truth_crossing(launch, z0_m: float) -> tuple[float, np.ndarray] | None:
    traj = fly_ball(launch.p_world, launch.v_world, launch.omega_world_radps, 4.0, surface=launch.surface)
    if not traj.bounces:
        return None
    t_b = traj.bounces[0][0]
    z = traj.p_world[:, 2]
    for i in range(1, len(z)):
        if traj.t_s[i] > t_b and z[i - 1] < z0_m <= z[i]:
            s = (z0_m - z[i - 1]) / (z[i] - z[i - 1])
            return traj.t_s[i - 1] + s * (traj.t_s[i] - traj.t_s[i - 1]), traj.p_world[i - 1] + s * (traj.p_world[i] - traj.p_world[i - 1])
    return None


def main(*, launches: int = 40, seed: int = 0, z0_m: float = 0.6, preset: str = "standard") -> None:
    model = BallModel()
    rows = {}
    for label, kwargs in (("flat, hard court middle (e 0.77, mu 0.60)", dict(spin="flat", surface_spread=False)),
                          ("flat, hard-court spread", dict(spin="flat")),
                          (f"{preset} mix, hard-court spread", dict())):  # fmt: skip
        machine = BallMachine(preset, seed, **kwargs)
        errs: dict[str, list[tuple[float, float]]] = {c: [] for c in SPIN_CLASSES}
        for _ in range(launches):
            launch = machine.sample()
            truth, est = _truth_crossing(launch, z0_m), _model_crossing(launch.p_world, launch.v_world, model, z0_m)
            if truth is None or est is None:
                continue
            errs[launch.spin_class].append((float(np.linalg.norm(truth[1] - est[1])), abs(truth[0] - est[0])))
        rows[label] = errs
    print(f"{preset}, seed {seed}, {launches} launches per row; gap at the first post-bounce rising crossing of z0 = {z0_m} m")
    print("| balls | class | n | hit-point gap median / p90 [cm] | hit-time gap median [ms] |")
    print("|---|---|---|---|---|")
    for label, errs in rows.items():
        for c, e in errs.items():
            if not e:
                continue
            d, t = np.array(e).T
            print(f"| {label} | {c} | {len(e)} | {100 * np.median(d):.1f} / {100 * np.percentile(d, 90):.1f} | {1000 * np.median(t):.1f} |")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--launches", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--z0", type=float, default=0.6, help="hit-plane height [m]")
    parser.add_argument("--preset", default="standard")
    a = parser.parse_args()
    main(launches=a.launches, seed=a.seed, z0_m=a.z0, preset=a.preset)
