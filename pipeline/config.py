"""The one top-level configuration tree (PipelineConfig) and dotted-path helpers for live tuning.

Every stage keeps its own frozen config next to its code; this module only nests them, so the
CLI, the console sliders and the HTTP API all change the same tree. A change is a new tree
built with ``replace_path(config, "estimation.gate_confidence", 0.99)``; nothing mutates a
config in place. Paths are attribute names joined by dots, with ``[i]`` to address one element
of a tuple field, e.g. ``"planner.reaction_window_s[1]"``.

Each quantity has one field: the swing timing is ``swing`` (the target generator is handed it),
the base motion limits are ``planner.limits`` (navigation saturates u_nav with the same ones), the
hit plane z0 is ``prediction.hit_height_m`` (the rollout intersects it and the planner prefers
contacts near it), the reaction window is ``planner.reaction_window_s`` (the export gate lets
through what the planner can still use), and the ball model is ``estimation.model`` (the EKF and
the rollout share it). The robot's fixed numbers are in pipeline.robot.
"""
from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from typing import Any

from pipeline.estimation.ekf import EkfConfig
from pipeline.estimation.prediction import PredictionConfig
from pipeline.perception.frontend import PerceptionConfig
from pipeline.perception.geometry import CameraIntrinsics, CameraMount
from pipeline.planning.executor_model import SONIC_EXECUTOR, ExecutorModel
from pipeline.planning.intercept import PlannerConfig
from pipeline.planning.swing import SwingConfig
from pipeline.planning.targets_config import TargetConfig
from pipeline.sonic.bridge import BridgeConfig
from pipeline.sonic.mapping import MappingConfig


class ConfigPathError(KeyError):
    """A dotted path that does not name a field of the config tree."""

    def __str__(self) -> str:  # KeyError quotes its message; show it plainly
        return str(self.args[0]) if self.args else ""


@dataclass(frozen=True, kw_only=True)
class CameraConfig:
    """Head RGB-D camera.

    intrinsics: colour-stream intrinsics (depth aligned to it)
    mount: pose of the optical frame on its parent body (torso_link)
    rate_hz: nominal frame rate, the perception loop's rate [Hz]
    """

    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics.d455)
    mount: CameraMount = field(default_factory=CameraMount)
    rate_hz: float = 60.0

    def __post_init__(self) -> None:
        if not 1.0 <= self.rate_hz <= 1000.0:
            raise ValueError(f"camera rate_hz must lie in [1, 1000] Hz, got {self.rate_hz}")


@dataclass(frozen=True, kw_only=True)
class SonicConfig:
    """SONIC link: the PUB bridge (endpoint, republish rate, safety limits) and the u_plan mapping.

    state_endpoint: where SONIC's deploy publishes g1_debug (our SUB connects) [-]
    """

    bridge: BridgeConfig = field(default_factory=BridgeConfig)
    mapping: MappingConfig = field(default_factory=MappingConfig)
    state_endpoint: str = "tcp://localhost:5557"


@dataclass(frozen=True, kw_only=True)
class LoopConfig:
    """Rates of the runtime's loops (paper V-B); the perception loop runs at camera.rate_hz.

    planning_hz: interception planner rate [Hz]; command_hz: SONIC command rate [Hz] (>= 100)
    snapshot_hz: how often readers get a new Snapshot [Hz]
    metrics_window_s: window of the measured rates, jitter and latency [s]
    """

    planning_hz: float = 50.0
    command_hz: float = 100.0
    snapshot_hz: float = 30.0
    metrics_window_s: float = 2.0

    def __post_init__(self) -> None:
        if not 1.0 <= self.planning_hz <= 1000.0:
            raise ValueError(f"planning_hz must lie in [1, 1000] Hz, got {self.planning_hz}")
        if not 100.0 <= self.command_hz <= 1000.0:
            raise ValueError(f"command_hz must lie in [100, 1000] Hz (SONIC's input rate), got {self.command_hz}")
        if self.snapshot_hz <= 0 or self.metrics_window_s <= 0:
            raise ValueError("snapshot_hz and metrics_window_s must be positive")


@dataclass(frozen=True, kw_only=True)
class WatchdogConfig:
    """Staleness limits on the runtime's clock.

    camera_stale_s: no camera frame for this long invalidates the plan (swing FSM sees no plan) [s]
    state_stale_s: no robot state for this long is a fault -> safe stop [s]
    bridge_stale_s: no SONIC message published for this long is a fault -> safe stop [s]
    grace_s: staleness is not judged during this long after Start (links come up) [s]
    """

    camera_stale_s: float = 0.25
    state_stale_s: float = 0.5
    bridge_stale_s: float = 0.5
    grace_s: float = 1.0


# The band of hitting heights intersected besides z0 (PredictionConfig.extra_hit_heights_m): the
# hitting height is designated per ball, so low post-bounce balls still get a contact [m]; 0.65 m pairs
# with PlannerConfig.min_pelvis_height_m 0.55 m (docs/BENCHMARKS.md, "Why the defaults").
HIT_HEIGHT_BAND_M: tuple[float, ...] = (0.65, 0.75, 0.85, 1.05, 1.15, 1.25)
# Export gate on the position sigma [m]: a first, still uncertain plan only moves the base (the swing
# commits near contact, when the track has converged), so a far, depth-noisy track may start the base.
EXPORT_POS_SIGMA_M = 0.3


@dataclass(frozen=True, kw_only=True)
class PipelineConfig:
    """Everything the perception-to-action pipeline and its runtime are tuned by."""

    camera: CameraConfig = field(default_factory=CameraConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    estimation: EkfConfig = field(default_factory=EkfConfig)
    prediction: PredictionConfig = field(
        default_factory=lambda: PredictionConfig(extra_hit_heights_m=HIT_HEIGHT_BAND_M, max_pos_sigma_m=EXPORT_POS_SIGMA_M)
    )
    # The planner plans for the default executor, a G1 under SONIC (executor_model.SONIC_EXECUTOR, measured on
    # the SONIC-faithful executor); pipeline_config_for_executor plans for another calibration.
    planner: PlannerConfig = field(default_factory=lambda: PlannerConfig(limits=SONIC_EXECUTOR.base_limits()))
    swing: SwingConfig = field(default_factory=SwingConfig)
    targets: TargetConfig = field(default_factory=TargetConfig)
    sonic: SonicConfig = field(default_factory=SonicConfig)
    loops: LoopConfig = field(default_factory=LoopConfig)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)


def pipeline_config_for_executor(model: ExecutorModel, config: PipelineConfig | None = None) -> PipelineConfig:
    """The config tree (default: PipelineConfig()) with the planner's base limits from an executor model (its
    calibration: executor_model.SONIC_EXECUTOR, IDEAL_EXECUTOR or ExecutorModel.load(calibrate-executor file))."""
    config = config or PipelineConfig()
    return dataclasses.replace(config, planner=dataclasses.replace(config.planner, limits=model.base_limits()))


_TOKEN = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")


def _parse(path: str) -> list[tuple[str, int | None]]:
    if not isinstance(path, str) or not path:
        raise ConfigPathError(f"config path must be a non-empty string, got {path!r}")
    tokens = []
    for part in path.split("."):
        m = _TOKEN.match(part)
        if m is None:
            raise ConfigPathError(f"malformed config path {path!r} at {part!r} (use a.b.c or a.b[i])")
        tokens.append((m.group(1), None if m.group(2) is None else int(m.group(2))))
    return tokens


def _field_names(obj: Any) -> list[str]:
    return [f.name for f in dataclasses.fields(obj)] if dataclasses.is_dataclass(obj) else []


def _child(obj: Any, name: str, index: int | None, path: str) -> Any:
    if name not in _field_names(obj):
        raise ConfigPathError(f"{path!r}: {type(obj).__name__} has no field {name!r}; fields: {', '.join(_field_names(obj))}")
    value = getattr(obj, name)
    if index is None:
        return value
    if not isinstance(value, tuple) or not 0 <= index < len(value):
        raise ConfigPathError(f"{path!r}: {name} is not a tuple with an element {index}")
    return value[index]


def get_path(config: Any, path: str) -> Any:
    """Value at a dotted path of a (nested) frozen dataclass."""
    obj = config
    for name, index in _parse(path):
        obj = _child(obj, name, index, path)
    return obj


def _set(obj: Any, tokens: list[tuple[str, int | None]], value: Any, path: str) -> Any:
    name, index = tokens[0]
    current = _child(obj, name, None, path)
    if index is not None:
        _child(obj, name, index, path)  # validates the index
    if len(tokens) == 1:
        new = value
    else:
        inner = current[index] if index is not None else current
        new = _set(inner, tokens[1:], value, path)
    if index is not None:
        items = list(current)
        items[index] = new
        new = tuple(items)
    # dataclasses.replace re-runs __post_init__, so each stage validates its own invariants.
    return dataclasses.replace(obj, **{name: new})


def replace_path(config: PipelineConfig, path: str, value: Any) -> PipelineConfig:
    """A new config tree with one value replaced (the stage's __post_init__ checks run again).

    Raises ConfigPathError for an unknown path, ValueError from a stage that rejects the value.
    """
    return _set(config, _parse(path), value, path)


def replace_paths(config: PipelineConfig, values: dict[str, Any]) -> PipelineConfig:
    """``replace_path`` for several values, applied in order."""
    for path, value in values.items():
        config = replace_path(config, path, value)
    return config
