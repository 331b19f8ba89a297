"""Task-specific filter of ball candidates (paper IV-A): confidence, aspect ratio, scale vs depth, colour.

A generic "sports ball" detector fires on anything round; a tennis ball is yellow-green, round
and of a known size, so its expected diameter at depth Z is f * 0.067 / Z pixels. Each rejection
is counted by reason so the console can show why candidates were dropped.
"""
from __future__ import annotations

import collections
from dataclasses import dataclass, field

import cv2
import numpy as np

from pipeline.perception.depth import DepthConfig, DepthEstimate, estimate_depth
from pipeline.perception.detection import Detection
from pipeline.perception.geometry import CameraIntrinsics

BALL_DIAMETER_M = 0.067
REJECT_REASONS = ("confidence", "aspect", "scale", "colour")


@dataclass(frozen=True, kw_only=True)
class TaskFilterConfig:
    """min_confidence: detector score threshold [-]; aspect_range: accepted width/height [-];
    ball_diameter_m [m]; scale_tolerance: accepted ratio observed/expected diameter (and inverse) [-];
    scale_slack_px: absolute slack on the diameter [px]; max_diameter_px: largest box without depth [px];
    hue_range_deg: tennis yellow-green hue [deg, 0-360]; min_saturation, min_value: HSV floors [0-1];
    min_colour_fraction: share of box-core pixels that must match [-]; small_box_px: below this
    diameter a single matching pixel suffices (the ball blends with its background) [px].
    """

    min_confidence: float = 0.4
    aspect_range: tuple[float, float] = (0.4, 2.5)
    ball_diameter_m: float = BALL_DIAMETER_M
    scale_tolerance: float = 2.0
    scale_slack_px: float = 2.0
    max_diameter_px: float = 120.0
    hue_range_deg: tuple[float, float] = (40.0, 110.0)
    min_saturation: float = 0.25
    min_value: float = 0.2
    min_colour_fraction: float = 0.2
    small_box_px: float = 5.0
    depth: DepthConfig = field(default_factory=DepthConfig)


@dataclass(frozen=True, kw_only=True)
class FilterResult:
    accepted: list[Detection]
    rejected: list[tuple[Detection, str]]


def colour_fraction(rgb: np.ndarray, box: np.ndarray, config: TaskFilterConfig) -> tuple[float, int]:
    """(fraction, count) of pixels in the inner box whose HSV lies in the tennis-ball range."""
    h, w = rgb.shape[:2]
    cu, cv = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    hw, hh = max((box[2] - box[0]) * 0.35, 0.75), max((box[3] - box[1]) * 0.35, 0.75)
    x0, x1 = max(int(np.floor(cu - hw)), 0), min(int(np.ceil(cu + hw)), w)
    y0, y1 = max(int(np.floor(cv - hh)), 0), min(int(np.ceil(cv + hh)), h)
    if x1 <= x0 or y1 <= y0:
        return 0.0, 0
    hsv = cv2.cvtColor(np.ascontiguousarray(rgb[y0:y1, x0:x1]), cv2.COLOR_RGB2HSV_FULL).reshape(-1, 3).astype(float)
    hue_deg = hsv[:, 0] * 360.0 / 256.0
    ok = (
        (hue_deg >= config.hue_range_deg[0]) & (hue_deg <= config.hue_range_deg[1])
        & (hsv[:, 1] / 255.0 >= config.min_saturation) & (hsv[:, 2] / 255.0 >= config.min_value)
    )
    return float(ok.mean()), int(ok.sum())


def check_detection(
    det: Detection, rgb: np.ndarray, depth_m: np.ndarray | None, intr: CameraIntrinsics | None, config: TaskFilterConfig
) -> str | None:
    """The first failed check's reason ("confidence" | "aspect" | "scale" | "colour"), or None if it passes."""
    if det.confidence < config.min_confidence:
        return "confidence"
    lo, hi = config.aspect_range
    if not lo <= det.aspect <= hi:
        return "aspect"
    diameter = det.size_px
    if diameter > config.max_diameter_px or diameter <= 0:
        return "scale"
    if depth_m is not None and intr is not None:
        est = estimate_depth(depth_m, det.center_uv, diameter / 2, config.depth)
        if isinstance(est, DepthEstimate):
            expected = intr.fx * config.ball_diameter_m / est.z_m
            tol = config.scale_tolerance
            if not (expected / tol - config.scale_slack_px <= diameter <= expected * tol + config.scale_slack_px):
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
    ) -> FilterResult:
        accepted, rejected = [], []
        for det in detections:
            reason = check_detection(det, rgb, depth_m, intr, self.config)
            if reason is None:
                accepted.append(det)
            else:
                rejected.append((det, reason))
                self.rejections[reason] += 1
        self.n_accepted += len(accepted)
        return FilterResult(accepted=accepted, rejected=rejected)
