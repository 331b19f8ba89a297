"""Ultralytics-exported YOLO ONNX detectors through onnxruntime (COCO "sports ball" = class 32 by default).

Accepts the exporter's raw head layout (1, 4 + nc, N): rows cx, cy, w, h (input pixels) then
one score per class. The image is letterboxed to the model's input size and the boxes are
mapped back to original pixels; class-wise NMS keeps the best overlapping box.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.perception.detection import Detection
from pipeline.perception.detector import DetectionSet
from pipeline.perception.letterbox import letterbox

log = logging.getLogger(__name__)

COCO_SPORTS_BALL = 32


class OnnxModelError(RuntimeError):
    """The ONNX file is missing or its output is not a YOLO (1, 4 + nc, N) head."""


@dataclass(frozen=True, kw_only=True)
class OnnxDetectorConfig:
    """class_id: class index of the ball [-]; score_threshold [-]; iou_threshold for NMS [-];
    input_size: (width, height) [px] when the model's input shape is dynamic; max_detections."""

    class_id: int = COCO_SPORTS_BALL
    score_threshold: float = 0.25
    iou_threshold: float = 0.45
    input_size: tuple[int, int] = (640, 640)
    max_detections: int = 10


def nms(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Indices kept by greedy non-maximum suppression, best first."""
    order = np.argsort(-scores)
    keep = []
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    while order.size:
        i = order[0]
        keep.append(i)
        xx1 = np.maximum(boxes[i, 0], boxes[order[1:], 0])
        yy1 = np.maximum(boxes[i, 1], boxes[order[1:], 1])
        xx2 = np.minimum(boxes[i, 2], boxes[order[1:], 2])
        yy2 = np.minimum(boxes[i, 3], boxes[order[1:], 3])
        inter = np.clip(xx2 - xx1, 0, None) * np.clip(yy2 - yy1, 0, None)
        iou = inter / np.maximum(area[i] + area[order[1:]] - inter, 1e-9)
        order = order[1:][iou <= iou_threshold]
    return np.array(keep, dtype=int)


def decode_yolo_output(out: np.ndarray, class_id: int, score_threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """(1, 4 + nc, N) head -> input-pixel boxes (M, 4) [x1, y1, x2, y2] and scores (M,) of ``class_id``."""
    if out.ndim != 3 or out.shape[0] != 1 or out.shape[1] < 5:
        raise OnnxModelError(f"expected a YOLO head of shape (1, 4 + nc, N), got {out.shape}")
    nc = out.shape[1] - 4
    if not 0 <= class_id < nc:
        raise OnnxModelError(f"class_id {class_id} out of range for a model with {nc} classes")
    pred = out[0]
    scores = pred[4 + class_id]
    keep = scores >= score_threshold
    cx, cy, w, h = pred[0, keep], pred[1, keep], pred[2, keep], pred[3, keep]
    return np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1), scores[keep]


class OnnxYoloDetector:
    """Same ``detect(rgb, search_center_uv=None, candidate_mask=None)`` interface as ``BallDetector``
    (always the letterboxed full frame: a generic detector's input size is fixed by its export)."""

    def __init__(self, model_path: str | Path, config: OnnxDetectorConfig = OnnxDetectorConfig()) -> None:
        import onnxruntime as ort

        path = Path(model_path)
        if not path.is_file():
            raise OnnxModelError(f"ONNX model {path} not found")
        try:
            self.session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        except Exception as exc:
            raise OnnxModelError(f"onnxruntime cannot load {path}: {exc}") from exc
        self.config = config
        inp = self.session.get_inputs()[0]
        self.input_name = inp.name
        shape = inp.shape  # (1, 3, H, W), possibly symbolic
        if isinstance(shape[2], int) and isinstance(shape[3], int):
            self.input_size = (int(shape[3]), int(shape[2]))
        else:
            self.input_size = config.input_size

    def detect(self, rgb: np.ndarray, search_center_uv: tuple[float, float] | None = None,
               candidate_mask: np.ndarray | None = None) -> DetectionSet:  # fmt: skip
        image, transform = letterbox(rgb, self.input_size)
        x = image.transpose(2, 0, 1)[None].astype(np.float32) / 255.0
        out = np.asarray(self.session.run(None, {self.input_name: x})[0])
        boxes, scores = decode_yolo_output(out, self.config.class_id, self.config.score_threshold)
        if len(boxes):
            keep = nms(boxes, scores, self.config.iou_threshold)[: self.config.max_detections]
            boxes, scores = transform.boxes_to_original(boxes[keep]), scores[keep]
        dets = [Detection(box=b, confidence=float(s), source="onnx") for b, s in zip(boxes, scores)]
        return DetectionSet(detections=dets, mode="full", transform=transform)
