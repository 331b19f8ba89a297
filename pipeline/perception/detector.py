"""Ball detector inference: letterboxed full-frame search without a track, a native crop around it otherwise.

Both modes map boxes back to original-image pixels through a ``LetterboxTransform``. Weights
are the ``.pt`` written by ``cyboracket train-detector``; the shipped ones live in
``pipeline/perception/weights/ball_detector.pt`` with a JSON sidecar describing their training.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from pipeline.perception.detection import Detection
from pipeline.perception.detector_net import BallDetectorNet, DetectorNetConfig, decode_output
from pipeline.perception.letterbox import LetterboxTransform, crop_around, letterbox

log = logging.getLogger(__name__)

DEFAULT_WEIGHTS = Path(__file__).resolve().parent / "weights" / "ball_detector.pt"


class DetectorWeightsError(RuntimeError):
    """The weights file is missing or not a BallDetectorNet checkpoint."""


@dataclass(frozen=True, kw_only=True)
class DetectorConfig:
    """full_input_size: (width, height) of the letterboxed full-frame input [px], multiples of 8;
    crop_size: side of the search crop around a track [px], multiple of 8;
    score_threshold: least heatmap score kept [-]; max_detections: most candidates per frame;
    duplicate_margin_px: a peak whose centre lies inside a stronger peak's box grown by this margin
    [input px] is the same ball (a motion-blurred ball's streak can hold two peaks) and is dropped."""

    full_input_size: tuple[int, int] = (424, 240)
    crop_size: int = 96
    score_threshold: float = 0.2
    max_detections: int = 5
    duplicate_margin_px: float = 1.0


@dataclass(frozen=True, kw_only=True)
class DetectionSet:
    """Candidates of one frame: ``mode`` is "full" or "crop"; ``transform`` maps input to image pixels."""

    detections: list[Detection]
    mode: str
    transform: LetterboxTransform = field(repr=False)


def suppress_duplicates(boxes: np.ndarray, scores: np.ndarray, margin_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Greedy suppression for boxes (N, 4) sorted by descending score: keep a box unless its centre lies
    inside a kept box grown by ``margin_px``."""
    keep: list[int] = []
    for i, b in enumerate(boxes):
        cu, cv = (b[0] + b[2]) / 2, (b[1] + b[3]) / 2
        if not any(boxes[k][0] - margin_px <= cu <= boxes[k][2] + margin_px and boxes[k][1] - margin_px <= cv <= boxes[k][3] + margin_px
                   for k in keep):  # fmt: skip
            keep.append(i)
    return boxes[keep], scores[keep]


def load_net(weights: str | Path = DEFAULT_WEIGHTS) -> BallDetectorNet:
    path = Path(weights)
    if not path.is_file():
        raise DetectorWeightsError(f"detector weights {path} not found (train them with `cyboracket train-detector`)")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        net = BallDetectorNet(DetectorNetConfig(**ckpt["net_config"]))
        net.load_state_dict(ckpt["state_dict"])
    except Exception as exc:  # a foreign or corrupt file: say which
        raise DetectorWeightsError(f"{path} is not a BallDetectorNet checkpoint: {exc}") from exc
    return net.eval()


class BallDetector:
    """Runs ``BallDetectorNet`` on an RGB image (H, W, 3) uint8."""

    def __init__(self, config: DetectorConfig = DetectorConfig(), weights: str | Path | BallDetectorNet = DEFAULT_WEIGHTS) -> None:
        if any(s % 8 for s in (*config.full_input_size, config.crop_size)):
            raise ValueError(f"input sizes must be multiples of 8, got {config.full_input_size}, {config.crop_size}")
        self.config = config
        self.net = weights if isinstance(weights, BallDetectorNet) else load_net(weights)
        self.net.eval()

    def _run(self, image: np.ndarray, transform: LetterboxTransform, mode: str) -> DetectionSet:
        x = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1)[None].float().div_(255.0)
        with torch.inference_mode():
            out = self.net(x)[0].numpy()
        boxes, scores = decode_output(out, self.config.score_threshold, self.config.max_detections)
        boxes, scores = suppress_duplicates(boxes, scores, self.config.duplicate_margin_px)
        boxes = transform.boxes_to_original(boxes)
        return DetectionSet(
            detections=[Detection(box=b, confidence=float(s), source=f"net-{mode}") for b, s in zip(boxes, scores)],
            mode=mode,
            transform=transform,
        )

    def detect_full(self, rgb: np.ndarray) -> DetectionSet:
        image, transform = letterbox(rgb, self.config.full_input_size)
        return self._run(image, transform, "full")

    def detect_crop(self, rgb: np.ndarray, center_uv: tuple[float, float]) -> DetectionSet:
        image, transform = crop_around(rgb, center_uv, self.config.crop_size)
        return self._run(image, transform, "crop")

    def detect(self, rgb: np.ndarray, search_center_uv: tuple[float, float] | None = None) -> DetectionSet:
        """Crop search around ``search_center_uv`` when given (a track exists), full frame otherwise."""
        if search_center_uv is None:
            return self.detect_full(rgb)
        return self.detect_crop(rgb, search_center_uv)
