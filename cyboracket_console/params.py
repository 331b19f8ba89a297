"""Registry of the tunable parameters: names, where they live in PipelineConfig, ranges, units, labels.

The console's sliders, the HTTP API, the CLI's ``--param NAME=VALUE`` and saved parameter sets
all speak these names. ``validate`` is the one boundary check (unknown name, non-finite or
out-of-range value -> ParamError); ``apply`` turns validated values into a new config tree.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.config import PipelineConfig, get_path, replace_path

PARAM_SET_FORMAT = "cyboracket.params/1"


class ParamError(ValueError):
    """A parameter name or value that the registry refuses; the message says why and what is valid."""


@dataclass(frozen=True, kw_only=True)
class ParamSpec:
    """One tunable parameter.

    name: stable public name; path: dotted path in PipelineConfig (see pipeline.config);
    min, max: inclusive range; step: slider step; default: value in the default config;
    unit: SI unit string ("" when dimensionless); label: human label; group: panel group;
    integer: the value is a count (rounded, must be integral)
    """

    name: str
    path: str
    min: float
    max: float
    step: float
    default: float
    unit: str
    label: str
    group: str
    integer: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "path": self.path, "min": self.min, "max": self.max, "step": self.step,
                "default": self.default, "unit": self.unit, "label": self.label, "group": self.group,
                "integer": self.integer}  # fmt: skip


def _spec(name: str, path: str, lo: float, hi: float, step: float, unit: str, label: str, group: str,
          integer: bool = False) -> ParamSpec:  # fmt: skip
    default = get_path(PipelineConfig(), path)
    return ParamSpec(name=name, path=path, min=lo, max=hi, step=step, default=float(default), unit=unit, label=label,
                     group=group, integer=integer)  # fmt: skip


def _default_specs() -> tuple[ParamSpec, ...]:
    return (
        # Estimation (paper IV-C): Mahalanobis gate and the flight/bounce model.
        _spec("gate_confidence", "estimation.gate_confidence", 0.9, 0.9999, 0.0005, "", "EKF gate confidence", "estimation"),
        _spec("bounce_height", "estimation.model.bounce_height_m", 0.0, 0.1, 0.001, "m", "bounce height z_b", "estimation"),
        _spec("restitution", "estimation.model.restitution", 0.5, 0.95, 0.01, "", "restitution e", "estimation"),
        _spec("k1", "estimation.model.k1_per_s", 0.0, 0.5, 0.005, "1/s", "linear drag k1", "estimation"),
        _spec("k2", "estimation.model.k2_per_m", 0.0, 0.05, 0.0005, "1/m", "quadratic drag k2", "estimation"),
        _spec("track_reset_gap", "estimation.reset_gap_s", 0.05, 2.0, 0.05, "s", "EKF track reset gap", "estimation"),
        # Prediction and export gate (paper IV-D).
        _spec("hit_height", "prediction.hit_height_m", 0.5, 1.6, 0.01, "m", "hit height z0", "prediction"),
        _spec("export_max_sigma", "prediction.max_pos_sigma_m", 0.01, 0.5, 0.005, "m", "export covariance threshold (sigma)", "prediction"),
        # Planner and swing (paper V-A, V-B).
        _spec("reaction_window_min", "planner.reaction_window_s[0]", 0.0, 1.0, 0.01, "s", "reaction window min", "planning"),
        _spec("reaction_window_max", "planner.reaction_window_s[1]", 0.3, 3.0, 0.05, "s", "reaction window max", "planning"),
        _spec("swing_lead", "swing.backswing_s", 0.12, 0.8, 0.01, "s", "execution window (backswing lead)", "planning"),
        _spec("forward_swing", "swing.forward_swing_s", 0.04, 0.3, 0.01, "s", "forward swing / half impact window", "planning"),
        # Perception front end (paper IV-A, IV-B).
        _spec("detector_confidence", "perception.task_filter.min_confidence", 0.05, 0.95, 0.01, "", "detector confidence (tracked)", "perception"),
        _spec("acquisition_confidence", "perception.task_filter.acquisition_min_confidence", 0.05, 0.95, 0.01, "", "detector confidence (no track)", "perception"),
        _spec("tracker_extrapolation_frames", "perception.tracker.max_missed_frames", 0, 30, 1, "frames", "tracker extrapolation frames", "perception", integer=True),
        _spec("tracker_reset_gap", "perception.tracker.max_dt_s", 0.02, 2.0, 0.01, "s", "tracker reset gap", "perception"),
        _spec("hue_min", "perception.task_filter.hue_range_deg[0]", 0.0, 360.0, 1.0, "deg", "ball hue min (HSV)", "perception"),
        _spec("hue_max", "perception.task_filter.hue_range_deg[1]", 0.0, 360.0, 1.0, "deg", "ball hue max (HSV)", "perception"),
        _spec("saturation_min", "perception.task_filter.min_saturation", 0.0, 1.0, 0.01, "", "ball saturation min (HSV)", "perception"),
        _spec("value_min", "perception.task_filter.min_value", 0.0, 1.0, 0.01, "", "ball value min (HSV)", "perception"),
    )  # fmt: skip


class ParamRegistry:
    """The registry: look up specs, validate values, apply them to a config, save and load sets."""

    def __init__(self, specs: tuple[ParamSpec, ...] | None = None) -> None:
        specs = _default_specs() if specs is None else specs
        self._specs = {s.name: s for s in specs}
        if len(self._specs) != len(specs):
            raise ValueError("parameter names must be unique")

    @property
    def specs(self) -> tuple[ParamSpec, ...]:
        return tuple(self._specs.values())

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._specs)

    def spec(self, name: str) -> ParamSpec:
        try:
            return self._specs[name]
        except (KeyError, TypeError):
            raise ParamError(f"unknown parameter {name!r}; valid: {', '.join(sorted(self._specs))}") from None

    def validate(self, name: str, value: Any) -> float | int:
        """The value as stored (float, or int for counts); ParamError on unknown name, bad or out-of-range value."""
        spec = self.spec(name)
        if isinstance(value, bool):
            raise ParamError(f"{name}: expected a number, got a boolean {value!r}")
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise ParamError(f"{name}: expected a number, got {value!r}") from None
        if not math.isfinite(number):
            raise ParamError(f"{name}: value must be finite, got {value!r}")
        if not spec.min <= number <= spec.max:
            unit = f" {spec.unit}" if spec.unit else ""
            raise ParamError(f"{name}: {number:g}{unit} outside [{spec.min:g}, {spec.max:g}]{unit}")
        if spec.integer:
            if number != round(number):
                raise ParamError(f"{name}: must be a whole number of {spec.unit or 'units'}, got {number:g}")
            return int(round(number))
        return number

    def validate_many(self, values: dict[str, Any]) -> dict[str, float | int]:
        """Validate every value (all or nothing)."""
        if not isinstance(values, dict):
            raise ParamError(f"parameter values must be a mapping of name -> number, got {type(values).__name__}")
        return {name: self.validate(name, value) for name, value in values.items()}

    def apply(self, config: PipelineConfig, values: dict[str, Any]) -> PipelineConfig:
        """A new config with the values set; ParamError if one is invalid or a stage rejects the combination."""
        checked = self.validate_many(values)
        new = config
        for name, value in checked.items():
            try:
                new = replace_path(new, self._specs[name].path, value)
            except ValueError as exc:  # a stage's own invariant, e.g. reaction window min < max
                raise ParamError(f"{name} = {value:g} rejected: {exc}") from exc
        return new

    def values(self, config: PipelineConfig) -> dict[str, float | int]:
        """Current value of every parameter in a config."""
        out: dict[str, float | int] = {}
        for spec in self._specs.values():
            v = get_path(config, spec.path)
            out[spec.name] = int(v) if spec.integer else float(v)
        return out

    def defaults(self) -> dict[str, float | int]:
        return {s.name: (int(s.default) if s.integer else s.default) for s in self._specs.values()}

    def to_dict(self, config: PipelineConfig) -> dict[str, Any]:
        """A JSON-ready parameter set of a config."""
        return {"format": PARAM_SET_FORMAT, "values": self.values(config)}

    def from_dict(self, data: Any, base: PipelineConfig | None = None) -> PipelineConfig:
        """The config a saved set describes, starting from ``base`` (defaults when None)."""
        if not isinstance(data, dict) or "values" not in data:
            raise ParamError("a parameter set is a mapping with a 'values' mapping (from ParamRegistry.to_dict)")
        fmt = data.get("format", PARAM_SET_FORMAT)
        if fmt != PARAM_SET_FORMAT:
            raise ParamError(f"unsupported parameter-set format {fmt!r}; expected {PARAM_SET_FORMAT!r}")
        return self.apply(base or PipelineConfig(), data["values"])

    def save(self, config: PipelineConfig, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(config), indent=2, sort_keys=True) + "\n")

    def load(self, path: str | Path, base: PipelineConfig | None = None) -> PipelineConfig:
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ParamError(f"cannot read parameter set {path}: {exc}") from exc
        return self.from_dict(data, base)


DEFAULT_REGISTRY = ParamRegistry()


def validate(name: str, value: Any) -> float | int:
    """``DEFAULT_REGISTRY.validate``."""
    return DEFAULT_REGISTRY.validate(name, value)


def to_dict(config: PipelineConfig) -> dict[str, Any]:
    return DEFAULT_REGISTRY.to_dict(config)


def from_dict(data: Any, base: PipelineConfig | None = None) -> PipelineConfig:
    return DEFAULT_REGISTRY.from_dict(data, base)
