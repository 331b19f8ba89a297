"""Executor choice and parameter files: ``make_executor("sonic" | "ideal", world, params_file)``.

- ``sonic`` (the default): sim.sonic_executor.SonicExecutor, a G1 under SONIC as faithfully as this
  project can model it without SONIC's weights.
- ``ideal``: sim.executor.WholeBodyExecutor, the earlier stand-in that realises the planner's own
  model (3 m/s and more, 5 m/s^2, 40 ms, stiff arms): an upper bound, not a robot.

A parameter file (JSON, written by ``cyboracket calibrate-executor``) holds ``{"base": {field: value}}``
with fields of sim.sonic_base.SonicBaseConfig; unknown fields are an error, missing ones keep their
defaults. Extra top-level keys (fit diagnostics such as ``arm_tracking_lag_s``) are kept for reading.
"""
from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

from sim.sonic_base import SonicBaseConfig, SonicBaseError

log = logging.getLogger(__name__)

EXECUTOR_KINDS = ("sonic", "ideal")
DEFAULT_EXECUTOR = "sonic"
_TUPLE_FIELDS = {"slow_walk_band_mps", "walk_band_mps", "run_band_mps"}


class ExecutorParamsError(ValueError):
    """An unknown executor kind or a bad parameter file."""


def base_config_to_dict(config: SonicBaseConfig) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(config).items()}


def base_config_from_dict(values: dict, defaults: SonicBaseConfig | None = None) -> SonicBaseConfig:
    """SonicBaseConfig from a dict of fields; raises ExecutorParamsError on unknown fields or bad values."""
    known = {f.name for f in dataclasses.fields(SonicBaseConfig)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ExecutorParamsError(f"unknown base parameters {unknown}; valid: {sorted(known)}")
    kwargs = {k: (tuple(float(x) for x in v) if k in _TUPLE_FIELDS else v) for k, v in values.items()}
    try:
        return dataclasses.replace(defaults or SonicBaseConfig(), **kwargs)
    except (SonicBaseError, TypeError) as exc:
        raise ExecutorParamsError(f"bad base parameters: {exc}") from exc


def save_params(path: str | Path, base: SonicBaseConfig, **extra) -> None:
    """Write a parameter file: the base config plus extra top-level entries (fit diagnostics)."""
    Path(path).write_text(json.dumps({"base": base_config_to_dict(base), **extra}, indent=2) + "\n")


def load_params(path: str | Path) -> tuple[SonicBaseConfig, dict]:
    """(base config, the whole file as a dict) of a parameter file."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ExecutorParamsError(f"cannot read executor parameters {p}: {exc}") from exc
    if not isinstance(data, dict) or not isinstance(data.get("base", {}), dict):
        raise ExecutorParamsError(f"{p}: expected {{'base': {{...}}}}")
    return base_config_from_dict(data.get("base", {})), data


def make_executor(kind: str, world, params_file: str | Path | None = None, kinematics=None):
    """The executor of a kind on a world (``params_file`` only for ``sonic``)."""
    if kind not in EXECUTOR_KINDS:
        raise ExecutorParamsError(f"unknown executor {kind!r}; choose one of {EXECUTOR_KINDS}")
    if kind == "ideal":
        if params_file is not None:
            raise ExecutorParamsError("--executor-params applies to the sonic executor only")
        from sim.executor import WholeBodyExecutor

        return WholeBodyExecutor(world, kinematics=kinematics)
    from sim.sonic_executor import SonicExecutor, SonicExecutorConfig

    config = SonicExecutorConfig()
    if params_file is not None:
        base, _ = load_params(params_file)
        config = dataclasses.replace(config, base=base)
        log.info("executor parameters from %s", params_file)
    return SonicExecutor(world, config, kinematics=kinematics)
