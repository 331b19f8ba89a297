"""The executor model the planner reads: how the whole-body controller realises u_nav and the stroke (a calibration).

The planner, the base-motion prediction, navigation and the stroke preview all read one
``ExecutorModel``: the base's response to a navigation command (dead time, velocity lag, speed
bands, acceleration envelope, speed cap), whether the pelvis height is commandable while walking,
and the arm's tracking lag. It is a calibration of the executor, not a shared constant: the
pipeline never imports the simulator. ``ExecutorModel.from_calibration`` reads the parameter set
``cyboracket calibrate-executor`` writes (``{"base": {SONIC base-response fields}, "arm_tracking_lag_s": ...}``),
the same file the simulator's SONIC-faithful executor loads, and reduces it to this model.

Base response model (what ``predict_base`` integrates; base_motion.predict_pursuit uses it):

    v_ref' = (v_cmd(t - command_delay_s) - v_ref) / velocity_lag_s        first-order lag after a dead time
    v'     = v_ref - v clipped to the acceleration envelope in the heading frame
             (forward max_accel_forward_mps2, backwards max_accel_backward_mps2, sideways max_accel_lateral_mps2)
    |v|   <= max_speed_mps; a commanded speed inside a mode is raised or lowered into that mode's band

How the defaults follow from SONIC's deploy (the SONIC-faithful executor's sourced parameters,
docs/BENCHMARKS.md "Executors", measured with ``python benchmarks/executor.py``):

- command_delay_s 0.10 = half the 10 Hz planner period (0.05, the plan waits for the next planner tick)
  + half the 0-20 ms pick-up jitter (0.01) + the 2-frame look-ahead at 50 Hz (0.04); the 8-frame (160 ms)
  linear cross-fade starts the new plan at once and is absorbed in the velocity lag. Checked against the
  SONIC-faithful base (sim/sonic_base.py) pursuing 18 goals 0.5-3.5 m away under navigation's law: 2.4 cm
  RMS position error over 2 s with these values (0.18, adding half the cross-fade: 6.9 cm).
- velocity_lag_s 0.275: SONIC's root spring (halflife 0.8 s, y = 2 ln 2 / 0.8) restarted at every 0.1 s
  replan (the planner's speed changes every cycle, and RUN replans every 0.1 s) closes
  1 - (1 - y T) e^(-y T) = 30.5 % of the velocity gap per T = 0.1 s: an equivalent first-order lag of
  -T / ln(0.695) = 0.275 s.
- bands: SONIC's gamepad clamps (gamepad.hpp): slow walk 0.2-0.8, walk 0.8-1.5, run 1.5-3.0 m/s; cap
  2.0 m/s (Unitree's G1); envelope 2.5 m/s^2 forward, 1.5 m/s^2 backwards and sideways (issue #15's G1
  envelope, realised by the executor: measured peaks 2.50 / 1.50 m/s^2).
- pelvis_height_commandable False: SONIC's kinematic planner uses ``height`` only in squat / kneel modes,
  so while walking or running the pelvis stays at the clip's standing height 0.789 m.
- arm_tracking_lag_s 0.017: the right arm behind its 50 Hz targets in a 3 Hz wrist sweep (measured).

``IDEAL_EXECUTOR`` is the ideal stand-in's own model (sim/executor.py: 40 ms latency, 5 m/s^2, bands to
7.5 m/s, a commandable pelvis height): what the planner assumed before, an upper bound.
"""
from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from pipeline.planning.base_motion import BaseMotionLimits


class ExecutorModelError(ValueError):
    """Invalid executor-model parameters or an unreadable calibration file."""


@dataclass(frozen=True, kw_only=True)
class ExecutorModel:
    """What the planner knows of the executor (see the module docstring for each default's source).

    name: label of the calibration ("sonic", "ideal", or a file's name) [-]
    command_delay_s: dead time from a navigation command to the start of the base's response, in [0, 1] [s]
    velocity_lag_s: first-order time constant of the base velocity behind the delayed command, in [0, 2] [s]
        (0: the velocity jumps to the command, inside the acceleration envelope)
    max_speed_mps: planar speed cap, > 0 [m/s]
    max_accel_forward_mps2 / max_accel_backward_mps2 / max_accel_lateral_mps2: acceleration envelope in the
        heading frame, each > 0 [m/s^2]
    slow_walk_band_mps / walk_band_mps / run_band_mps: (lo, hi) commanded speed per locomotion mode, the
        executor raises or lowers a command into its mode's band, 0 <= lo <= hi [m/s]
    max_yaw_rate_radps / max_yaw_accel_radps2: heading limits, > 0 [rad/s, rad/s^2]
    pelvis_height_commandable: the executor realises the commanded pelvis height while walking [-]
    standing_pelvis_height_m: the pelvis height when the height is not commandable, > 0 [m]
    arm_tracking_lag_s: the arm's delay behind its targets at stroke frequencies, in [-0.1, 0.2] [s]
    """

    name: str = "sonic"
    command_delay_s: float = 0.10
    velocity_lag_s: float = 0.275
    max_speed_mps: float = 2.0
    max_accel_forward_mps2: float = 2.5
    max_accel_backward_mps2: float = 1.5
    max_accel_lateral_mps2: float = 1.5
    slow_walk_band_mps: tuple[float, float] = (0.2, 0.8)
    walk_band_mps: tuple[float, float] = (0.8, 1.5)
    run_band_mps: tuple[float, float] = (1.5, 3.0)
    max_yaw_rate_radps: float = 2.0
    max_yaw_accel_radps2: float = 16.3
    pelvis_height_commandable: bool = False
    standing_pelvis_height_m: float = 0.789
    arm_tracking_lag_s: float = 0.017

    def __post_init__(self) -> None:
        if not 0.0 <= self.command_delay_s <= 1.0:
            raise ExecutorModelError(f"command_delay_s must lie in [0, 1] s, got {self.command_delay_s!r}")
        if not 0.0 <= self.velocity_lag_s <= 2.0:
            raise ExecutorModelError(f"velocity_lag_s must lie in [0, 2] s, got {self.velocity_lag_s!r}")
        for name in ("max_speed_mps", "max_accel_forward_mps2", "max_accel_backward_mps2", "max_accel_lateral_mps2",
                     "max_yaw_rate_radps", "max_yaw_accel_radps2", "standing_pelvis_height_m"):  # fmt: skip
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ExecutorModelError(f"ExecutorModel.{name} must be finite and > 0, got {value!r}")
        for name in ("slow_walk_band_mps", "walk_band_mps", "run_band_mps"):
            band = getattr(self, name)
            if len(band) != 2 or not 0.0 <= band[0] <= band[1]:
                raise ExecutorModelError(f"ExecutorModel.{name} must be (lo, hi) with 0 <= lo <= hi, got {band!r}")
        if not -0.1 <= self.arm_tracking_lag_s <= 0.2:
            raise ExecutorModelError(f"arm_tracking_lag_s must lie in [-0.1, 0.2] s, got {self.arm_tracking_lag_s!r}")

    # --- derived figures ---------------------------------------------------------------------------
    @property
    def min_accel_mps2(self) -> float:
        """The smallest acceleration of the envelope [m/s^2]: what the base can count on in any direction."""
        return min(self.max_accel_forward_mps2, self.max_accel_backward_mps2, self.max_accel_lateral_mps2)

    @property
    def effective_latency_s(self) -> float:
        """Dead time plus the velocity lag [s]: how far behind a constant-velocity command the base's position
        settles (a first-order lag trails its input by its time constant)."""
        return self.command_delay_s + self.velocity_lag_s

    def realised_speed(self, speed_mps: float, band: tuple[float, float]) -> float:
        """The speed [m/s] the executor realises for a command inside a mode's band (clamped, then capped)."""
        if speed_mps <= 0.0:
            return 0.0
        return min(min(max(float(speed_mps), band[0]), band[1]), self.max_speed_mps)

    def base_limits(self) -> "BaseMotionLimits":
        """BaseMotionLimits for the time-optimal feasibility check: the speed cap, the smallest acceleration of
        the envelope, the effective latency, the yaw limits, and this model for the predictions.

        A model without a velocity lag, with an isotropic envelope and a commandable pelvis height is fully
        described by those limits (the ideal stand-in's): it is not attached, so the predictions keep the
        limits' own trapezoid-and-latency model."""
        from pipeline.planning.base_motion import BaseMotionLimits

        isotropic = self.max_accel_forward_mps2 == self.max_accel_backward_mps2 == self.max_accel_lateral_mps2
        plain = self.velocity_lag_s == 0.0 and isotropic and self.pelvis_height_commandable
        return BaseMotionLimits(
            max_speed_mps=self.max_speed_mps, max_accel_mps2=self.min_accel_mps2,
            max_yaw_rate_radps=self.max_yaw_rate_radps, max_yaw_accel_radps2=self.max_yaw_accel_radps2,
            command_latency_s=self.effective_latency_s, executor=None if plain else self,
        )  # fmt: skip

    def pelvis_height(self, wanted_m: float, lo_m: float, hi_m: float) -> float:
        """The pelvis height [m] to plan a contact with: the wanted one clipped to [lo, hi] when the executor
        realises it, else its standing height."""
        if self.pelvis_height_commandable:
            return float(np.clip(wanted_m, lo_m, hi_m))
        return self.standing_pelvis_height_m

    # --- calibration files -------------------------------------------------------------------------
    @classmethod
    def from_calibration(cls, values: Mapping[str, Any], name: str = "calibrated") -> "ExecutorModel":
        """The model of a calibrate-executor parameter set: ``{"base": {...}, "arm_tracking_lag_s": ...}``.

        Base fields read (SONIC's base response; missing ones take SONIC's defaults): planner_period_s,
        control_period_s, look_ahead_frames, pickup_jitter_s, pickup_delay_s, position_halflife_s,
        replan_interval_run_s, max_speed_mps, max_accel_{forward,backward,lateral}_mps2, {slow_walk,walk,run}_band_mps,
        max_yaw_rate_radps, max_yaw_accel_radps2. Other fields are ignored (they do not change the model)."""
        if not isinstance(values, Mapping):
            raise ExecutorModelError(f"an executor calibration is a mapping, got {type(values).__name__}")
        base = values.get("base", {})
        if not isinstance(base, Mapping):
            raise ExecutorModelError("an executor calibration's 'base' entry must be a mapping of fields")

        def get(key: str, default: float) -> float:
            value = base.get(key, default)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ExecutorModelError(f"calibration field base.{key} must be a number, got {value!r}") from None
            if not math.isfinite(value):
                raise ExecutorModelError(f"calibration field base.{key} must be finite, got {value!r}")
            return value

        planner_period = get("planner_period_s", 0.1)
        control_period = get("control_period_s", 0.02)
        delay = (0.5 * planner_period + 0.5 * get("pickup_jitter_s", 0.02) + get("pickup_delay_s", 0.0)
                 + get("look_ahead_frames", 2) * control_period)  # the cross-fade is absorbed in the lag
        halflife = get("position_halflife_s", 0.8)
        if not halflife > 0.0:
            raise ExecutorModelError(f"calibration field base.position_halflife_s must be > 0, got {halflife!r}")
        lag = spring_equivalent_lag(halflife, get("replan_interval_run_s", planner_period))

        def band(key: str, default: tuple[float, float]) -> tuple[float, float]:
            value = base.get(key, default)
            try:
                lo, hi = (float(v) for v in value)
            except (TypeError, ValueError):
                raise ExecutorModelError(f"calibration field base.{key} must be (lo, hi), got {value!r}") from None
            return (lo, hi)

        defaults = cls()
        arm_lag = values.get("arm_tracking_lag_s", defaults.arm_tracking_lag_s)
        return cls(
            name=name, command_delay_s=delay, velocity_lag_s=lag, max_speed_mps=get("max_speed_mps", defaults.max_speed_mps),
            max_accel_forward_mps2=get("max_accel_forward_mps2", defaults.max_accel_forward_mps2),
            max_accel_backward_mps2=get("max_accel_backward_mps2", defaults.max_accel_backward_mps2),
            max_accel_lateral_mps2=get("max_accel_lateral_mps2", defaults.max_accel_lateral_mps2),
            slow_walk_band_mps=band("slow_walk_band_mps", defaults.slow_walk_band_mps),
            walk_band_mps=band("walk_band_mps", defaults.walk_band_mps), run_band_mps=band("run_band_mps", defaults.run_band_mps),
            max_yaw_rate_radps=get("max_yaw_rate_radps", defaults.max_yaw_rate_radps),
            max_yaw_accel_radps2=get("max_yaw_accel_radps2", defaults.max_yaw_accel_radps2),
            arm_tracking_lag_s=float(arm_lag) if arm_lag is not None and math.isfinite(float(arm_lag)) else defaults.arm_tracking_lag_s,
        )  # fmt: skip

    @classmethod
    def load(cls, path: str | Path) -> "ExecutorModel":
        """The model of a calibrate-executor parameter file (JSON); ExecutorModelError when it cannot be read."""
        p = Path(path)
        try:
            data = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ExecutorModelError(f"cannot read executor calibration {p}: {exc}") from exc
        return cls.from_calibration(data, name=p.stem)

    def with_values(self, **values: Any) -> "ExecutorModel":
        """A copy with some fields replaced (ExecutorModelError on an unknown field)."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ExecutorModelError(f"unknown ExecutorModel fields {unknown}; valid: {sorted(known)}")
        return replace(self, **values)


def spring_equivalent_lag(halflife_s: float, replan_period_s: float) -> float:
    """First-order time constant [s] equivalent to a critically damped velocity spring of halflife_s [s] that is
    restarted every replan_period_s [s]: the spring closes 1 - (1 - y T) e^(-y T) of the gap per period,
    y = 2 ln 2 / halflife (SONIC's spring rate)."""
    y = 2.0 * math.log(2.0) / halflife_s
    T = max(float(replan_period_s), 1e-3)
    remaining = (1.0 - y * T) * math.exp(-y * T)
    if remaining <= 0.0:
        return 0.0  # the spring closes the gap within one period
    return -T / math.log(remaining)


def accel_bound(model: ExecutorModel, yaw_rad: float, dv_world_xy: np.ndarray) -> np.ndarray:
    """The velocity change dv (2,) [m/s] scaled into the acceleration envelope over one unit of time: each
    heading-frame component clipped to its limit (forward / backwards / sideways), as a per-second rate."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    fwd = c * dv_world_xy[0] + s * dv_world_xy[1]
    lat = -s * dv_world_xy[0] + c * dv_world_xy[1]
    fwd = min(max(fwd, -model.max_accel_backward_mps2), model.max_accel_forward_mps2)
    lat = min(max(lat, -model.max_accel_lateral_mps2), model.max_accel_lateral_mps2)
    return np.array([c * fwd - s * lat, s * fwd + c * lat])


SONIC_EXECUTOR = ExecutorModel()
IDEAL_EXECUTOR = ExecutorModel(
    name="ideal", command_delay_s=0.06, velocity_lag_s=0.0, max_speed_mps=3.0, max_accel_forward_mps2=5.0,
    max_accel_backward_mps2=5.0, max_accel_lateral_mps2=5.0, slow_walk_band_mps=(0.1, 0.8), walk_band_mps=(0.8, 2.5),
    run_band_mps=(2.5, 7.5), max_yaw_rate_radps=2.0, max_yaw_accel_radps2=6.0, pelvis_height_commandable=True,
    standing_pelvis_height_m=0.793, arm_tracking_lag_s=0.0,
)  # fmt: skip
EXECUTOR_MODELS: dict[str, ExecutorModel] = {"sonic": SONIC_EXECUTOR, "ideal": IDEAL_EXECUTOR}


def executor_model_for(kind_or_path: str) -> ExecutorModel:
    """The model of an executor kind ("sonic", "ideal") or of a calibration file path."""
    if kind_or_path in EXECUTOR_MODELS:
        return EXECUTOR_MODELS[kind_or_path]
    if Path(kind_or_path).suffix == ".json":
        return ExecutorModel.load(kind_or_path)
    raise ExecutorModelError(f"unknown executor model {kind_or_path!r}; choose one of {sorted(EXECUTOR_MODELS)} or a .json calibration")


def executor_model_of(executor: str, executor_params: str | None = None) -> ExecutorModel:
    """The model of the executor an entry point runs: its calibration file when one is loaded, else its kind's
    measured model ("sonic", "ideal"). Every entry point (eval, sweep, run, console) plans with it."""
    return ExecutorModel.load(executor_params) if executor_params else executor_model_for(executor)
