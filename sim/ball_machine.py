"""Seeded ball machine: named launch distributions solved so the ball bounces at a sampled point.

A launch samples a machine position near the opponent's baseline, a speed, a target bounce
point in the robot's half and a lateral offset where the ball passes the robot's start line
(x = 0). The azimuth is fixed by the plan-view line through the target (drag acts along v,
so the flight stays in one vertical plane); the elevation is the low solution of "first
bounce at the target" found by bracketing and bisection with the estimator's drag model.
Samples that cannot reach the target or do not clear the net by a margin are redrawn.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pipeline.court import Court
from pipeline.estimation.dynamics import BallModel


class BallMachineError(ValueError):
    """Unknown preset, or a distribution that yields no feasible launch."""


@dataclass(frozen=True, kw_only=True)
class LaunchPreset:
    """Launch distribution (uniform ranges, world frame).

    x_m, y_m, z_m: machine (launch point) ranges [m]
    speed_mps: launch speed range [m/s]
    bounce_x_m: first-bounce distance range along x in the robot's half [m]
    lateral_band_m: |y| where the ball crosses x = 0 (the robot's start line) [m]
    net_clearance_m: minimum clearance over the net tape [m]
    """

    x_m: tuple[float, float]
    y_m: tuple[float, float]
    z_m: tuple[float, float]
    speed_mps: tuple[float, float]
    bounce_x_m: tuple[float, float]
    lateral_band_m: float
    net_clearance_m: float = 0.15


PRESETS: dict[str, LaunchPreset] = {
    "easy": LaunchPreset(x_m=(17.0, 18.5), y_m=(-0.5, 0.5), z_m=(0.8, 1.1), speed_mps=(9.0, 13.0),
                         bounce_x_m=(4.0, 6.0), lateral_band_m=0.6),
    "standard": LaunchPreset(x_m=(23.0, 24.0), y_m=(-1.0, 1.0), z_m=(0.8, 1.2), speed_mps=(12.0, 22.0),
                             bounce_x_m=(3.5, 7.5), lateral_band_m=1.5),
    "hard": LaunchPreset(x_m=(23.0, 24.5), y_m=(-2.0, 2.0), z_m=(0.8, 1.3), speed_mps=(18.0, 28.0),
                         bounce_x_m=(2.5, 8.0), lateral_band_m=2.5),
}  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class Launch:
    """One ball launch: state at release (world frame) and where it came from.

    p_world: release position (3,) [m]; v_world: release velocity (3,) [m/s];
    preset: preset name ("explicit" for hand-given launches); seed, index: the sampling stream;
    p_bounce_target: intended first-bounce point (3,) [m] (None for explicit launches)
    """

    p_world: np.ndarray
    v_world: np.ndarray
    preset: str
    seed: int
    index: int
    p_bounce_target: np.ndarray | None = field(default=None)

    @property
    def speed_mps(self) -> float:
        return float(np.linalg.norm(self.v_world))

    def to_dict(self) -> dict:
        """JSON-friendly dict."""
        return {
            "p_world": [float(x) for x in self.p_world],
            "v_world": [float(x) for x in self.v_world],
            "preset": self.preset,
            "seed": self.seed,
            "index": self.index,
            "p_bounce_target": None if self.p_bounce_target is None else [float(x) for x in self.p_bounce_target],
        }


def explicit_launch(p_world: np.ndarray, v_world: np.ndarray, index: int = 0) -> Launch:
    """A launch given directly by position (3,) [m] and velocity (3,) [m/s]."""
    p, v = np.asarray(p_world, dtype=float), np.asarray(v_world, dtype=float)
    if p.shape != (3,) or v.shape != (3,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
        raise BallMachineError(f"explicit launch needs finite 3-vectors, got p={p!r} v={v!r}")
    return Launch(p_world=p, v_world=v, preset="explicit", seed=-1, index=index)


def first_bounce(p0: np.ndarray, v0: np.ndarray, model: BallModel, court: Court, dt_s: float = 0.005,
                 t_max_s: float = 4.0) -> tuple[np.ndarray | None, float]:  # fmt: skip
    """Fly the estimator's model a(v) = g - k1 v - k2 |v| v (midpoint RK2, scalar math) to the first court contact.

    Returns (p_bounce (3,) or None if it never lands, lowest clearance over the net [m]).
    """
    px, py, pz = (float(c) for c in p0)
    vx, vy, vz = (float(c) for c in v0)
    k1, k2, g, r = model.k1_per_s, model.k2_per_m, model.gravity_mps2, model.radius_m
    net_x = court.net_x_m
    clearance = math.inf
    h = 0.5 * dt_s
    for _ in range(int(t_max_s / dt_s)):
        c = k1 + k2 * math.sqrt(vx * vx + vy * vy + vz * vz)
        mx, my, mz = vx - h * c * vx, vy - h * c * vy, vz - h * (c * vz + g)
        c = k1 + k2 * math.sqrt(mx * mx + my * my + mz * mz)
        nx, ny, nz = px + dt_s * mx, py + dt_s * my, pz + dt_s * mz
        if (px - net_x) * (nx - net_x) <= 0.0 and px != nx:
            s = (net_x - px) / (nx - px)
            y, z = py + s * (ny - py), pz + s * (nz - pz)
            clearance = min(clearance, z - r - court.net_height_at(y))
        if nz <= r:
            s = (pz - r) / (pz - nz)
            return np.array([px + s * (nx - px), py + s * (ny - py), r]), clearance
        px, py, pz = nx, ny, nz
        vx, vy, vz = vx - dt_s * c * mx, vy - dt_s * c * my, vz - dt_s * (c * mz + g)
    return None, clearance


def solve_elevation(p0: np.ndarray, azimuth_rad: float, speed_mps: float, range_m: float, model: BallModel,
                    court: Court) -> float | None:  # fmt: skip
    """Lowest elevation [rad] whose first bounce lies range_m (plan-view distance) from p0, or None."""

    def bounce_range(elevation: float) -> float:
        v = speed_mps * np.array([math.cos(elevation) * math.cos(azimuth_rad),
                                  math.cos(elevation) * math.sin(azimuth_rad), math.sin(elevation)])  # fmt: skip
        p_b, _ = first_bounce(p0, v, model, court)
        return -math.inf if p_b is None else float(np.hypot(p_b[0] - p0[0], p_b[1] - p0[1]))

    grid = np.deg2rad(np.arange(-10.0, 31.0, 2.5))
    prev_e, prev_r = grid[0], bounce_range(grid[0])
    for e in grid[1:]:
        r = bounce_range(e)
        if prev_r <= range_m <= r:
            lo, hi = prev_e, e
            for _ in range(22):
                mid = 0.5 * (lo + hi)
                if bounce_range(mid) < range_m:
                    lo = mid
                else:
                    hi = mid
            return 0.5 * (lo + hi)
        if r < prev_r:  # past the maximum-range elevation: the low solution does not exist
            return None
        prev_e, prev_r = e, r
    return None


class BallMachine:
    """Seeded sampler of launches from a named preset: ``BallMachine("standard", seed).sample()``."""

    def __init__(self, preset: str = "standard", seed: int = 0, *, model: BallModel | None = None,
                 court: Court | None = None, max_attempts: int = 50) -> None:  # fmt: skip
        if preset not in PRESETS:
            raise BallMachineError(f"unknown ball-machine preset {preset!r}; choose one of {sorted(PRESETS)}")
        self.preset_name = preset
        self.preset = PRESETS[preset]
        self.seed = seed
        self.model = model or BallModel()
        self.court = court or Court()
        self._rng = np.random.default_rng(seed)
        self._index = 0
        self._max_attempts = max_attempts

    def sample(self) -> Launch:
        """Next launch of the stream (deterministic for a given preset and seed)."""
        pr, rng = self.preset, self._rng
        for _ in range(self._max_attempts):
            p0 = np.array([rng.uniform(*pr.x_m), rng.uniform(*pr.y_m), rng.uniform(*pr.z_m)])
            speed = rng.uniform(*pr.speed_mps)
            x_b = rng.uniform(*pr.bounce_x_m)
            y_cross = rng.uniform(-pr.lateral_band_m, pr.lateral_band_m)
            # Plan-view line from the machine through (0, y_cross): the bounce point lies on it.
            azimuth = math.atan2(y_cross - p0[1], 0.0 - p0[0])
            y_b = p0[1] + (x_b - p0[0]) * math.tan(azimuth)
            range_m = math.hypot(x_b - p0[0], y_b - p0[1])
            elevation = solve_elevation(p0, azimuth, speed, range_m, self.model, self.court)
            if elevation is None:
                continue
            v0 = speed * np.array([math.cos(elevation) * math.cos(azimuth), math.cos(elevation) * math.sin(azimuth),
                                   math.sin(elevation)])  # fmt: skip
            p_b, clearance = first_bounce(p0, v0, self.model, self.court)
            if p_b is None or clearance < pr.net_clearance_m:
                continue
            launch = Launch(p_world=p0, v_world=v0, preset=self.preset_name, seed=self.seed, index=self._index,
                            p_bounce_target=np.array([x_b, y_b, self.model.radius_m]))  # fmt: skip
            self._index += 1
            return launch
        raise BallMachineError(
            f"preset {self.preset_name!r} gave no feasible launch in {self._max_attempts} attempts; widen its ranges"
        )
