"""Registry of the tunable parameters: names, where they live in PipelineConfig, ranges, units, labels.

The console's sliders, the HTTP API, the CLI's ``--param NAME=VALUE`` and saved parameter sets
all speak these names. ``validate`` is the one boundary check (unknown name, non-finite or
out-of-range value -> ParamError); ``apply`` turns validated values into a new config tree.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.config import PipelineConfig, get_path, replace_path

PARAM_SET_FORMAT = "cyboracket.params/1"
PARAM_FILE_MODE = 0o600  # parameter sets are the operator's tuning: not world-readable
_QUOTE_CHARS = 40  # refusals quote at most this much of a bad name or value


def _quote(value: Any) -> str:
    """repr() of a refused input, cut to a short prefix: an error message never echoes a whole request."""
    text = repr(value)
    return text if len(text) <= _QUOTE_CHARS else f"{text[:_QUOTE_CHARS]}... ({len(text)} chars)"


@dataclass(frozen=True, kw_only=True)
class RangePair:
    """Two parameters that bound one interval: the value of `low` must stay strictly below `high`.

    The reaction window is refused by the planner's own invariant; the hue band has none in the
    task filter (an inverted band silently empties the colour mask), so the registry checks every
    pair itself, the same way, at every boundary (API, console, CLI, saved sets).
    """

    low: str
    high: str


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


def _default_pairs() -> tuple[RangePair, ...]:
    return (
        RangePair(low="reaction_window_min", high="reaction_window_max"),
        RangePair(low="hue_min", high="hue_max"),
    )


class ParamRegistry:
    """The registry: look up specs, validate values, apply them to a config, save and load sets.

    pairs: interval bounds checked together (None: the default pairs whose names all exist in specs)
    """

    def __init__(self, specs: tuple[ParamSpec, ...] | None = None, pairs: tuple[RangePair, ...] | None = None) -> None:
        specs = _default_specs() if specs is None else specs
        self._specs = {s.name: s for s in specs}
        if len(self._specs) != len(specs):
            raise ValueError("parameter names must be unique")
        if pairs is None:
            pairs = tuple(p for p in _default_pairs() if p.low in self._specs and p.high in self._specs)
        for pair in pairs:
            if pair.low not in self._specs or pair.high not in self._specs:
                raise ValueError(f"range pair {pair.low}/{pair.high} names a parameter the registry lacks")
        self.pairs = pairs
        self._last_values: tuple[PipelineConfig, dict[str, float | int]] | None = None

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
            raise ParamError(f"unknown parameter {_quote(name)}; valid: {', '.join(sorted(self._specs))}") from None

    def validate(self, name: str, value: Any, *, allow_text: bool = True) -> float | int:
        """The value as stored (float, or int for counts); ParamError on unknown name, bad or out-of-range value.

        allow_text: accept a numeric string ("1.0"), as the command line's --param NAME=VALUE gives;
            False at JSON boundaries (API, saved sets), where a number must be a JSON number
        """
        spec = self.spec(name)
        if isinstance(value, bool):
            raise ParamError(f"{name}: expected a number, got a boolean {value!r}")
        if isinstance(value, str) and not allow_text:
            raise ParamError(f"{name}: expected a number, got the string {_quote(value)}")
        if not isinstance(value, (int, float, str)):
            raise ParamError(f"{name}: expected a number, got {type(value).__name__} {_quote(value)}")
        try:
            number = float(value)
        except (TypeError, ValueError, OverflowError):
            raise ParamError(f"{name}: expected a number, got {_quote(value)}") from None
        if not math.isfinite(number):
            raise ParamError(f"{name}: value must be finite, got {_quote(value)}")
        if not spec.min <= number <= spec.max:
            unit = f" {spec.unit}" if spec.unit else ""
            raise ParamError(f"{name}: {number:g}{unit} outside [{spec.min:g}, {spec.max:g}]{unit}")
        if spec.integer:
            if number != round(number):
                raise ParamError(f"{name}: must be a whole number of {spec.unit or 'units'}, got {number:g}")
            return int(round(number))
        return number

    def validate_many(self, values: dict[str, Any], *, allow_text: bool = True) -> dict[str, float | int]:
        """Validate every value (all or nothing); pairs given together must be ordered (see check_pairs)."""
        if not isinstance(values, dict):
            raise ParamError(f"parameter values must be a mapping of name -> number, got {type(values).__name__}")
        checked = {name: self.validate(name, value, allow_text=allow_text) for name, value in values.items()}
        self.check_pairs(checked)
        return checked

    def check_pairs(self, values: dict[str, float | int]) -> None:
        """ParamError when a range pair present in `values` (validated numbers) has low >= high."""
        for pair in self.pairs:
            if pair.low in values and pair.high in values and not values[pair.low] < values[pair.high]:
                spec = self._specs[pair.low]
                unit = f" {spec.unit}" if spec.unit else ""
                raise ParamError(f"{pair.low} = {values[pair.low]:g}{unit} must stay below {pair.high} = "
                                 f"{values[pair.high]:g}{unit} (an empty or inverted range)")  # fmt: skip

    def apply(self, config: PipelineConfig, values: dict[str, Any], *, allow_text: bool = True) -> PipelineConfig:
        """A new config with the values set; ParamError if one is invalid or a stage rejects the combination."""
        checked = self.validate_many(values, allow_text=allow_text)
        self.check_pairs({**self.values(config), **checked})
        new = config
        for name, value in checked.items():
            try:
                new = replace_path(new, self._specs[name].path, value)
            except ValueError as exc:  # a stage's own invariant, e.g. reaction window min < max
                raise ParamError(f"{name} = {value:g} rejected: {exc}") from exc
        return new

    def values(self, config: PipelineConfig) -> dict[str, float | int]:
        """Current value of every parameter in a config (a new dict; the last config's values are remembered,
        since configs are frozen and the snapshot asks for them at every publication)."""
        last = self._last_values
        if last is not None and last[0] is config:
            return dict(last[1])
        out: dict[str, float | int] = {}
        for spec in self._specs.values():
            v = get_path(config, spec.path)
            out[spec.name] = int(v) if spec.integer else float(v)
        self._last_values = (config, out)
        return dict(out)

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
        return self.apply(base or PipelineConfig(), data["values"], allow_text=False)

    def save(self, config: PipelineConfig, path: str | Path) -> None:
        write_param_file(path, self.to_dict(config))

    def load(self, path: str | Path, base: PipelineConfig | None = None) -> PipelineConfig:
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ParamError(f"cannot read parameter set {path}: {exc}") from exc
        return self.from_dict(data, base)


def write_param_file(path: str | Path, data: dict[str, Any]) -> None:
    """Write a parameter set as JSON, readable by its owner only (PARAM_FILE_MODE), whatever the umask.

    An existing file keeps its content until the new one is complete (written beside it, then renamed).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, PARAM_FILE_MODE)
    try:
        os.fchmod(fd, PARAM_FILE_MODE)  # an older tmp file or a loose umask would leave other bits
        with os.fdopen(fd, "w") as f:
            f.write(json.dumps(data, indent=2, sort_keys=True) + "\n")
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)


DEFAULT_REGISTRY = ParamRegistry()


def validate(name: str, value: Any) -> float | int:
    """``DEFAULT_REGISTRY.validate``."""
    return DEFAULT_REGISTRY.validate(name, value)


def to_dict(config: PipelineConfig) -> dict[str, Any]:
    return DEFAULT_REGISTRY.to_dict(config)


def from_dict(data: Any, base: PipelineConfig | None = None) -> PipelineConfig:
    return DEFAULT_REGISTRY.from_dict(data, base)
