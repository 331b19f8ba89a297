"""Task-specific filter of ball candidates (paper IV-A): confidence, aspect ratio, scale vs depth, colour.

A generic "sports ball" detector fires on anything round; a tennis ball is yellow-green, round
and of a known size, so its expected diameter at depth Z is f * 0.067 / Z pixels. Each rejection
is counted by reason so the console can show why candidates were dropped.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np

from pipeline.perception.depth import DepthConfig
from pipeline.perception.detection import Detection
from pipeline.perception.geometry import CameraIntrinsics

BALL_DIAMETER_M = 0.067
REJECT_REASONS = ("confidence", "aspect", "scale", "colour")
ACQUISITION_MODES = ("colour", "native", "full")  # BallDetector modes without a track


@dataclass(frozen=True, kw_only=True)
class TaskFilterConfig:
    """min_confidence: detector score threshold of tracked ("crop" mode) detections, and of detections
    whose search mode is unknown [-]; acquisition_min_confidence: the threshold of detections found
    without a track (modes in ``ACQUISITION_MODES``), whose boxes nothing else vets - no track gate,
    one frame - so a false positive starts a wrong track; 0.5 by the validation rule in the weights'
    sidecar ``ball_detector.json`` (gates) [-]; aspect_range: accepted width/height [-];
    ball_diameter_m [m]; scale_tolerance: accepted ratio observed/expected diameter (and inverse) [-];
    scale_slack_px: absolute slack on the diameter [px]; max_diameter_px: largest box without depth [px];
    hue_range_deg: tennis yellow-green hue [deg, 0-360]; min_saturation, min_value: HSV floors [0-1];
    min_colour_fraction: share of box-core pixels that must match [-]; small_box_px: below this
    diameter a single matching pixel suffices (the ball blends with its background) [px];
    min_valid_depth_fraction: least share of the ball's own pixels with valid depth for the depth to
    refute the box's scale (``scale_fits_some_depth``) [-].
    """

    min_confidence: float = 0.45
    acquisition_min_confidence: float = 0.5
    aspect_range: tuple[float, float] = (0.4, 2.5)
    ball_diameter_m: float = BALL_DIAMETER_M
    scale_tolerance: float = 2.0
    scale_slack_px: float = 2.0
    max_diameter_px: float = 120.0
    hue_range_deg: tuple[float, float] = (40.0, 110.0)
    min_saturation: float = 0.25
    min_value: float = 0.1
    min_colour_fraction: float = 0.2
    small_box_px: float = 5.0
    min_valid_depth_fraction: float = 0.5
    depth: DepthConfig = field(default_factory=DepthConfig)

    def __post_init__(self) -> None:
        for name in ("min_confidence", "acquisition_min_confidence"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
                raise ValueError(f"TaskFilterConfig.{name} must be a score in [0, 1], got {value!r}")

    def confidence_gate(self, mode: str | None) -> float:
        """The score threshold of a detection found in detector ``mode`` ("crop", "colour", ...; None: unknown)."""
        return self.acquisition_min_confidence if mode in ACQUISITION_MODES else self.min_confidence


def detection_mode(det: Detection) -> str | None:
    """The search mode ``BallDetector`` found ``det`` in, read from its source "net-<mode>"; None for other sources."""
    return det.source[4:] if det.source.startswith("net-") else None


@dataclass(frozen=True, kw_only=True)
class FilterResult:
    accepted: list[Detection]
    rejected: list[tuple[Detection, str]]


def tennis_colour_mask(rgb: np.ndarray, config: TaskFilterConfig) -> np.ndarray:
    """(H, W) bool: pixels of ``rgb`` (H, W, 3) uint8 whose HSV lies in the tennis-ball range of ``config``.

    OpenCV's full-range HSV has hue in 256 steps per turn and saturation/value in 0-255, so the
    thresholds become the integer bounds ceil(40 * 256 / 360) = 29 ... floor(110 * 256 / 360) = 78 etc.
    """
    import cv2  # imported on use: the config and the core stay importable without OpenCV

    hsv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV_FULL)
    h0, h1 = config.hue_range_deg
    lower = (math.ceil(h0 * 256.0 / 360.0 - 1e-9), math.ceil(config.min_saturation * 255.0 - 1e-9),
             math.ceil(config.min_value * 255.0 - 1e-9))  # fmt: skip
    upper = (math.floor(h1 * 256.0 / 360.0 + 1e-9), 255, 255)
    return cv2.inRange(hsv, lower, upper) > 0


def colour_fraction(rgb: np.ndarray, box: np.ndarray, config: TaskFilterConfig) -> tuple[float, int]:
    """(fraction, count) of pixels in the inner box whose HSV lies in the tennis-ball range."""
    h, w = rgb.shape[:2]
    cu, cv = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    hw, hh = max((box[2] - box[0]) * 0.35, 0.75), max((box[3] - box[1]) * 0.35, 0.75)
    x0, x1 = max(int(np.floor(cu - hw)), 0), min(int(np.ceil(cu + hw)), w)
    y0, y1 = max(int(np.floor(cv - hh)), 0), min(int(np.ceil(cv + hh)), h)
    if x1 <= x0 or y1 <= y0:
        return 0.0, 0
    ok = tennis_colour_mask(rgb[y0:y1, x0:x1], config)
    return float(ok.mean()), int(ok.sum())


def scale_fits_some_depth(depth_m: np.ndarray, det: Detection, focal_px: float, config: TaskFilterConfig,
                          rgb: np.ndarray | None = None) -> bool:  # fmt: skip
    """Does some valid depth sample of the ball's own pixels in the box's window put a ball of the box's size there?

    A ball at centre depth Z is f D / Z pixels wide; the box of diameter d fits depth Z when
    f D / Z / tol - slack <= d <= f D / Z * tol + slack. One fitting sample suffices: a ball beside a
    nearer object keeps its own pixels in the window, whereas a yellow-green thing of the wrong size
    has no pixel at a depth where a ball would look like it. With ``rgb`` (H, W, 3) given, only the
    window's tennis-coloured pixels are the ball's own: a pole partly in front of a ball, or a nearer
    object beside it, throws the D455's stereo shadow over the ball's pixels, and the window's valid
    depth is then all the pole's (a 23 px ball at 1.4 m behind a pole at 0.7 m). Without such a pixel
    every sample counts. Samples of which less than ``min_valid_depth_fraction`` have valid depth cannot
    refute the box (True): the few that do are mixed pixels at the pole's edge, or a motion-blurred
    ball smeared over it, and carry the pole's depth.
    """
    h, w = depth_m.shape
    half = max(config.depth.min_half_window_px, config.depth.window_scale * det.size_px / 2)
    u, v = det.center_uv
    x0, x1 = max(int(np.floor(u - half)), 0), min(int(np.ceil(u + half)), w)
    y0, y1 = max(int(np.floor(v - half)), 0), min(int(np.ceil(v + half)), h)
    if x1 <= x0 or y1 <= y0:
        return True
    z = depth_m[y0:y1, x0:x1]
    if rgb is not None:
        own = tennis_colour_mask(rgb[y0:y1, x0:x1], config)
        if own.any():
            z = z[own]
    z = z.ravel()
    valid = np.isfinite(z) & (z >= config.depth.min_range_m) & (z <= config.depth.max_range_m)
    if not valid.any() or valid.mean() < config.min_valid_depth_fraction:
        return True
    z = z[valid]
    expected = focal_px * config.ball_diameter_m / (z + config.depth.surface_to_centre_m)
    d, tol, slack = det.size_px, config.scale_tolerance, config.scale_slack_px
    return bool(np.any((expected / tol - slack <= d) & (d <= expected * tol + slack)))


def check_detection(
    det: Detection, rgb: np.ndarray, depth_m: np.ndarray | None, intr: CameraIntrinsics | None, config: TaskFilterConfig,
    mode: str | None = None,
) -> str | None:
    """The first failed check's reason ("confidence" | "aspect" | "scale" | "colour"), or None if it passes.

    ``mode`` is the detector's search mode (``DetectionSet.mode``) and picks the confidence gate
    (``TaskFilterConfig.confidence_gate``); None reads it from ``det.source`` (``detection_mode``).
    """
    if det.confidence < config.confidence_gate(mode if mode is not None else detection_mode(det)):
        return "confidence"
    lo, hi = config.aspect_range
    if not lo <= det.aspect <= hi:
        return "aspect"
    diameter = det.size_px
    if diameter > config.max_diameter_px or diameter <= 0:
        return "scale"
    if depth_m is not None and intr is not None and not scale_fits_some_depth(depth_m, det, intr.fx, config, rgb):
        return "scale"
    fraction, count = colour_fraction(rgb, det.box, config)
    if diameter < config.small_box_px:
        if count < 1:
            return "colour"
    elif fraction < config.min_colour_fraction:
        return "colour"
    return None


class TaskFilter:
    """Stateful wrapper that counts rejections by reason over its lifetime."""

    def __init__(self, config: TaskFilterConfig = TaskFilterConfig()) -> None:
        self.config = config
        self.rejections: collections.Counter[str] = collections.Counter({r: 0 for r in REJECT_REASONS})
        self.n_accepted = 0

    def filter(
        self,
        detections: list[Detection],
        rgb: np.ndarray,
        depth_m: np.ndarray | None = None,
        intr: CameraIntrinsics | None = None,
        mode: str | None = None,
    ) -> FilterResult:
        """Split ``detections`` into accepted and rejected; ``mode``: the detector's search mode, see ``check_detection``."""
        accepted, rejected = [], []
        for det in detections:
            reason = check_detection(det, rgb, depth_m, intr, self.config, mode)
            if reason is None:
                accepted.append(det)
            else:
                rejected.append((det, reason))
                self.rejections[reason] += 1
        self.n_accepted += len(accepted)
        return FilterResult(accepted=accepted, rejected=rejected)
